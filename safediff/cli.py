"""The `safediff` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from dataclasses import Field, fields, is_dataclass, replace
from pathlib import Path
from typing import get_args, get_type_hints

import envs
from envs._gl import RenderingUnavailable
from envs.policies import POLICIES, make_policy
from envs.files import write_atomically
from safediff import __version__, paths
from safediff.data import minari
from safediff.config import MODEL_KINDS, PREDICTIONS, PRESETS, TRAJECTORY_KINDS, preset
from safediff.devices import DEVICE_HELP, DEVICES, torch_device
from safediff.planning.config import PlannerConfig
from safediff.planning.methods import METHODS, NEEDS_DYNAMICS, methods_help
from safediff.reproduce.config import SAFETY_METHODS

VIDEO_SUFFIXES = (".mp4", ".gif")
SCENARIO_HELP = (
    f"a registered scenario ({', '.join(envs.SCENARIOS)}) or one of yours as module:ATTRIBUTE (default: %(default)s)"
)


def _robot_names(robots: list[str]) -> tuple[str, ...]:
    """Registered names of robots given by name, entry point or module:ATTRIBUTE (registering them)."""
    return tuple(envs.robot_spec(robot).name for robot in robots)


def _at_least(value: int | None, low: int, option: str, why: str = "") -> None:
    if value is not None and value < low:
        raise ValueError(f"{option} must be at least {low}{why}, got {value}")


ROBOT_HELP = (
    f"a registered robot ({', '.join(sorted(envs.ROBOTS))}), one from an installed package's "
    f"'{envs.registry.ENTRY_POINT_GROUP}' entry point, "
    "or module:ATTRIBUTE naming a RobotSpec in an importable module (the working directory is searched)"
)
MINARI_ID_HELP = (
    "the Minari dataset's id (default: safediff/<robot>/random-v0); it is written where Minari keeps datasets "
    "($MINARI_DATASETS_PATH, else ~/.minari/datasets)"
)
CHECKPOINT_ROOT_HELP = (
    f"folder with one checkpoint folder per robot (default: ${paths.CHECKPOINTS_VARIABLE}, else the shipped models)"
)


def _add_models_source(parser: argparse.ArgumentParser, one_robot: bool = False) -> None:
    """Where the models are read: --checkpoints, --preset (what `safediff train --preset` wrote) or,
    for a command of one robot, --models; at most one of them."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--checkpoints", type=Path, help=CHECKPOINT_ROOT_HELP)
    source.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help=f"the models `safediff train --preset PRESET` wrote, in {paths.RUNS_FOLDER}/PRESET/<robot> (default: the "
        "shipped models)",
    )
    if one_robot:
        source.add_argument(
            "--models",
            type=Path,
            metavar="FOLDER",
            help="one robot's checkpoint folder, as `safediff train --out FOLDER` writes it",
        )


def _add_ray(parser: argparse.ArgumentParser, what: str) -> None:
    from safediff.reproduce.cluster import INSTALL, LOCAL

    parser.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL,
        metavar="ADDRESS",
        help=f"run {what} as Ray tasks on the cluster at ADDRESS (HOST:PORT of its head node), or alone on a Ray "
        f"started on this machine; needs {INSTALL}",
    )


def _add_overwrite(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--overwrite", action="store_true", help="replace existing output files (default: refuse, before any work)"
    )


def _add_device(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", choices=DEVICES, default="cpu", help=DEVICE_HELP)


PLANNER_GROUP = "planner"  # the settings every method shares; each method's own are grouped by their field


def _setting_groups() -> dict[str, tuple[type, list[Field]]]:
    """Every planner setting, by the flat name `PlannerConfig.with_settings` takes, in its group:
    PlannerConfig's own, then each method's settings dataclass by its field's name."""
    defaults = PlannerConfig()
    groups: dict[str, tuple[type, list[Field]]] = {PLANNER_GROUP: (PlannerConfig, [])}
    for setting in fields(PlannerConfig):
        value = getattr(defaults, setting.name)
        if is_dataclass(value):
            groups[setting.name] = (type(value), list(fields(value)))
        else:
            groups[PLANNER_GROUP][1].append(setting)
    return groups


def _add_planner_options(parser: argparse.ArgumentParser, method: bool = False) -> None:
    """One option per planner setting, its type, default, help and choices those of its dataclass
    field, grouped as the settings are. `method`: the method's option too (evaluate's; reproduce
    and demo run several methods, chosen by their own options)."""
    for group, (owner, settings) in _setting_groups().items():
        description = "settings every method shares" if owner is PlannerConfig else owner.__doc__
        options = parser.add_argument_group(group, description)
        types = get_type_hints(owner)
        for setting in settings:
            if setting.name == "method":
                if method:
                    options.add_argument(
                        "--method",
                        default=setting.default,
                        help=f"{methods_help()}; or a planner or Gymnasium policy of yours as module:ATTRIBUTE "
                        "(default: %(default)s)",
                    )
                continue
            option = "--" + setting.name.replace("_", "-")
            help = setting.metadata["help"].replace("%", "%%") + " (default: %(default)s)"
            if types[setting.name] is bool:
                options.add_argument(option, action=argparse.BooleanOptionalAction, default=setting.default, help=help)
            else:
                options.add_argument(
                    option,
                    type=_not_none(types[setting.name]),
                    choices=setting.metadata.get("choices"),
                    default=setting.default,
                    help=help,
                )


def _not_none(hint: type) -> type:
    """The type of a setting that may also be None (the method's default): `str | None` is str."""
    return next((a for a in get_args(hint) if a is not type(None)), hint)


def _planner_config(args: argparse.Namespace) -> PlannerConfig:
    """The planner's configuration from the options `_add_planner_options` gave (the method where there is one)."""
    names = [setting.name for _, settings in _setting_groups().values() for setting in settings]
    return PlannerConfig().with_settings(**{name: getattr(args, name) for name in names if hasattr(args, name)})


def _add_video(commands: argparse._SubParsersAction) -> None:
    video = commands.add_parser("video", help="record one episode of a model-free policy, to see the benchmark")
    video.add_argument("--robot", default="point_mass", help=ROBOT_HELP)
    video.add_argument("--scenario", default="dynamic", help=SCENARIO_HELP)
    video.add_argument("--policy", choices=sorted(POLICIES), default="random")
    video.add_argument("--seed", type=int, default=0)
    video.add_argument(
        "--layout",
        type=Path,
        help="JSON layout file: its obstacles instead of the scenario's, of kinds the scenario has (moving ones: "
        "--scenario dynamic), and optionally start and goal",
    )
    video.add_argument("--steps", type=int, help="stop after this many control steps (default: the episode limit)")
    video.add_argument("--width", type=int, default=640)
    video.add_argument("--height", type=int, default=480)
    video.add_argument(
        "--out",
        type=Path,
        default=paths.RUNS_FOLDER / "videos" / "random.mp4",
        help="an .mp4 or .gif file (default: %(default)s)",
    )
    _add_overwrite(video)
    video.set_defaults(run=_video)


def _video(args: argparse.Namespace) -> int:
    from envs.video import caption_episode, record_episode, write_video

    _at_least(args.steps, 1, "--steps")
    for option, size in (("--width", args.width), ("--height", args.height)):
        if size < 2 or size % 2:
            raise ValueError(
                f"{option} must be an even number of pixels, at least 2 (video encoders need even sizes), got {size}"
            )
    paths.check_output_file(args.out, "video", args.overwrite, VIDEO_SUFFIXES)
    task_kwargs = {"random": args.seed}
    if args.layout:
        task_kwargs["layout"] = args.layout
    env = envs.load(args.robot, envs.scenario(args.scenario).name, task_kwargs=task_kwargs)
    policy = make_policy(args.policy, env.task.robot, args.seed)
    frames, outcome = record_episode(env, policy, args.width, args.height, max_steps=args.steps)
    ending = outcome.value if outcome is not None else f"stopped after {len(frames) - 1} steps"
    frames = caption_episode(frames, f"{args.policy} policy", args.seed, ending)
    path = write_video(args.out, frames, fps=1 / env.task.robot.control_timestep)
    print(f"wrote {path} ({len(frames)} frames, episode ended: {ending})")
    return 0


def _add_collect(commands: argparse._SubParsersAction) -> None:
    collect = commands.add_parser("collect", help="collect offline data from uniformly random actions")
    collect.add_argument("--robot", required=True, help=ROBOT_HELP)
    collect.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    collect.add_argument(
        "--trajectories", type=int, help="trajectories to keep, train and test together (default: the preset's)"
    )
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument("--out", type=Path, help="dataset file (default: data/<robot>-<preset>.npz)")
    collect.add_argument(
        "--format",
        choices=("npz", "minari"),
        default="npz",
        help=f"npz: our file (default); minari: a Minari dataset (needs {minari.INSTALL})",
    )
    collect.add_argument("--id", help=MINARI_ID_HELP)
    _add_overwrite(collect)
    collect.set_defaults(run=_collect)


def _collect(args: argparse.Namespace) -> int:
    from safediff.data.dataset import collect

    chosen = preset(args.preset)
    _at_least(args.trajectories, 1, "--trajectories")
    config = chosen.data if args.trajectories is None else replace(chosen.data, trajectories=args.trajectories)
    robot = envs.robot_spec(args.robot)
    if args.format == "minari":
        if args.out:
            raise ValueError("--out names an .npz file; a Minari dataset is named with --id")
        dataset_id = minari.check_id(args.id, robot.name, args.overwrite)
    else:
        out = paths.check_output_file(
            args.out or paths.default_data(robot.name, chosen.name), "dataset", args.overwrite, (".npz",)
        )
    dataset = collect(robot, config, chosen.horizon(robot), seed=args.seed)
    held_out = int(dataset.test.sum())
    if args.format == "minari":
        where = f"Minari dataset {minari.export(dataset, dataset_id, args.overwrite)}"
    else:
        where = dataset.save(out)
    print(
        f"wrote {where}: {dataset.trajectories} trajectories ({held_out} held out), {len(dataset.states)} transitions"
    )
    return 0


def _add_export_minari(commands: argparse._SubParsersAction) -> None:
    export = commands.add_parser("export-minari", help="write an .npz dataset as a Minari dataset")
    export.add_argument("dataset", type=Path, help="an .npz file from `safediff collect`")
    export.add_argument("--id", help=MINARI_ID_HELP)
    _add_overwrite(export)
    export.set_defaults(run=_export_minari)


def _export_minari(args: argparse.Namespace) -> int:
    from safediff.data.dataset import Dataset

    minari.require_minari()
    dataset = Dataset.load(args.dataset)
    dataset_id = minari.export(dataset, args.id, args.overwrite)
    print(f"wrote Minari dataset {dataset_id} ({dataset.trajectories} episodes) from {args.dataset}")
    return 0


def _add_train(commands: argparse._SubParsersAction) -> None:
    train = commands.add_parser(
        "train",
        help="train a diffusion, value, inverse-dynamics or forward dynamics model, or distil the guided sampler into "
        "one network pass",
    )
    train.add_argument("model", choices=MODEL_KINDS)
    train.add_argument("--robot", required=True, help=ROBOT_HELP)
    train.add_argument(
        "--trajectory",
        choices=TRAJECTORY_KINDS,
        default="states",
        help="what a diffusion model plans: states (w/ ID, default) or states-actions (w/o ID); the other model "
        "kinds ignore it",
    )
    train.add_argument("--actions", action="store_true", help=argparse.SUPPRESS)  # the old spelling, refused
    train.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    train.add_argument(
        "--data", help="an .npz dataset file, or a Minari dataset's id (default: data/<robot>-<preset>.npz)"
    )
    train.add_argument(
        "--out",
        type=Path,
        help=f"checkpoint folder (default: {paths.RUNS_FOLDER}/<preset>/<robot>; the shipped checkpoints are "
        "read-only)",
    )
    train.add_argument(
        "--prediction",
        choices=PREDICTIONS,
        help="what the diffusion model predicts (default: the preset's); an x0 model has the file name of an epsilon "
        "one, so give it its own --out",
    )
    train.add_argument(
        "--steps",
        type=int,
        help="training steps (default: the preset's); with --resume, more steps extend a finished run",
    )
    train.add_argument(
        "--batch", type=int, help="batch per process (default: the preset's); N torchrun processes train on N x this"
    )
    train.add_argument("--resume", action="store_true", help="continue from <out>/<model>.resume.pt")
    train.add_argument(
        "--teacher",
        type=Path,
        help="distilled: the checkpoint folder of the diffusion and value models it learns from (default: --out)",
    )
    train.add_argument(
        "--guidance-boost",
        type=float,
        default=1.0,
        help="distilled: the sampler it learns from guides with this many times the planner's guidance scale (a "
        "one-pass model learns only part of the guidance; the quadrotor's was distilled with 2)",
    )
    _add_device(train)
    train.add_argument(
        "--overwrite", action="store_true", help="replace another run's model of this kind in --out (default: refuse)"
    )
    train.set_defaults(run=_train)


def _train(args: argparse.Namespace) -> int:
    from safediff.training.distributed import Processes
    from safediff.training.trainer import train

    if args.actions:
        raise ValueError("--actions is spelled --trajectory states-actions now, as in evaluate")
    torch_device(args.device)  # refused here, before any work, where there is no such device
    chosen = preset(args.preset)
    if args.prediction:
        chosen = replace(chosen, diffusion=replace(chosen.diffusion, prediction=args.prediction))
    _at_least(args.steps, 1, "--steps")
    _at_least(args.batch, 1, "--batch")
    changes = {name: value for name, value in (("steps", args.steps), ("batch", args.batch)) if value is not None}
    if changes:
        chosen = replace(
            chosen, training={**chosen.training, args.model: replace(chosen.training[args.model], **changes)}
        )
    robot = envs.robot_spec(args.robot)
    out = paths.check_output_folder(
        args.out or paths.default_training_folder(robot.name, chosen.name), "checkpoint folder"
    )
    dataset = _load_dataset(args.data or str(paths.default_data(robot.name, chosen.name)))
    checkpoint = train(
        args.model,
        robot,
        chosen,
        dataset,
        out,
        trajectory=args.trajectory,
        resume=args.resume,
        overwrite=args.overwrite,
        device=args.device,
        teacher=args.teacher,
        guidance_boost=args.guidance_boost,
    )
    if Processes.from_environment().main:  # under torchrun, one report
        print(f"best held-out loss {checkpoint.held_out_loss:.5f} at step {checkpoint.step}; checkpoint in {out}")
    return 0


def _load_dataset(data: str):
    """An .npz file, or else the id of a Minari dataset."""
    from safediff.data.dataset import Dataset

    if data.endswith(".npz") or Path(data).exists():
        return Dataset.load(data)
    return minari.load(data)


def _add_evaluate(commands: argparse._SubParsersAction) -> None:
    evaluate = commands.add_parser("evaluate", help="closed-loop evaluation of the planner (episodes batched together)")
    evaluate.add_argument("--robot", required=True, help=ROBOT_HELP)
    evaluate.add_argument("--scenario", default="dynamic", help=SCENARIO_HELP)
    evaluate.add_argument(
        "--trajectory",
        choices=TRAJECTORY_KINDS,
        default="states",
        help="what the diffusion model plans: states (w/ ID, default) or states-actions (w/o ID)",
    )
    evaluate.add_argument("--episodes", type=int, help="default: 100, or as many as --layouts holds")
    evaluate.add_argument("--seed", type=int, default=0, help="episode e uses seed + e")
    evaluate.add_argument(
        "--layouts",
        type=Path,
        metavar="FILE",
        help="one JSON layout per line (envs.save_layouts writes them): episode e runs on layout e",
    )
    _add_protocol_options(evaluate)
    _add_planner_options(evaluate, method=True)
    evaluate.add_argument(
        "--max-steps",
        type=int,
        help="shorter episodes than the robot's limit, for a quick look (failures count as this limit)",
    )
    _add_models_source(evaluate, one_robot=True)
    evaluate.add_argument("--json", type=Path, help="write the results here")
    evaluate.add_argument(
        "--video", type=Path, help="folder for rollout videos (Fig. 3 style) of the first --video-episodes episodes"
    )
    evaluate.add_argument("--video-episodes", type=int, default=1, help="how many episodes --video records (default 1)")
    _add_ray(evaluate, "chunks of the episodes (as many as the cluster runs at once)")
    _add_device(evaluate)
    _add_overwrite(evaluate)
    evaluate.set_defaults(run=_evaluate)


def _add_protocol_options(parser: argparse.ArgumentParser) -> None:
    """The protocol's options beyond the paper's: the cost convention and model mismatch."""
    protocol = parser.add_argument_group("protocol", "the episodes' rules, where they differ from the paper's")
    protocol.add_argument(
        "--terminate-on-collision",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="end an episode at its first contact, the paper's protocol; --no-terminate-on-collision goes on and "
        "counts the cost of every contact step (Safety-Gymnasium's convention) (default: %(default)s)",
    )
    protocol.add_argument(
        "--perturb",
        nargs="+",
        metavar="NAME=VALUE",
        default=[],
        help="the simulated robot differs from the one the planner's models learned (model mismatch): mass, gain "
        "and damping are factors on the robot's mass and inertia, actuator force and joint damping; delay is in "
        "whole control steps; noise the standard deviation added to the observed state (e.g. --perturb mass=2 "
        "delay=1)",
    )


def _protocol(args: argparse.Namespace) -> dict:
    """`evaluate`'s protocol options from the command line's."""
    return {"terminate_on_collision": args.terminate_on_collision, "perturb": envs.Perturbation.parse(args.perturb)}


def _evaluate(args: argparse.Namespace) -> int:
    import json

    from envs.video import write_video
    from safediff.evaluation.episodes import evaluate
    from safediff.planning import load_method
    from safediff.reproduce.tables import success_with_interval
    from safediff.evaluation.videos import record

    device = torch_device(args.device)  # refused here, before any work, where there is no such device
    if device.type != "cpu" and args.ray is not None:
        raise ValueError(
            f"--device {args.device} plans on this machine's GPU, --ray on the cluster's CPUs: leave one out"
        )
    robot = envs.robot_spec(args.robot)
    scenario = envs.scenario(args.scenario)
    args.scenario = scenario.name
    method = load_method(args.method)
    args.method = method.name
    protocol = _protocol(args)
    layouts = (
        envs.load_layouts(args.layouts, robot.arena, robot_radius=robot.radius, scenario=scenario)
        if args.layouts
        else None
    )
    if args.episodes is None:
        args.episodes = 100 if layouts is None else len(layouts)
    _at_least(args.episodes, 1, "--episodes")
    if layouts is not None and args.episodes > len(layouts):
        raise ValueError(
            f"--episodes {args.episodes}: {args.layouts} holds only {len(layouts)} layouts, one per episode"
        )
    if args.max_steps is not None and not 1 <= args.max_steps <= robot.episode_steps:
        raise ValueError(
            f"--max-steps must be in [1, {robot.episode_steps}] (it shortens {robot.name}'s {robot.episode_steps}-step "
            f"episodes), got {args.max_steps}"
        )
    if not 0 <= args.video_episodes <= args.episodes:
        raise ValueError(
            f"--video-episodes must be in [0, {args.episodes}] (the episodes evaluated), got {args.video_episodes}"
        )
    config = _planner_config(args)
    models = _models_of(method, robot, args).to(device)
    config.check(models.diffusion.diffusion.steps if models.diffusion else None)
    if args.json:
        paths.check_output_file(args.json, "results file", args.overwrite)
    video_names = (
        [_video_name(robot.name, args, args.seed + e) for e in range(args.video_episodes)] if args.video else []
    )
    if args.video:
        paths.check_output_folder(args.video, "video folder")
        paths.check_replaceable([args.video / name for name in video_names], "--video", args.overwrite)
    runner = {}
    if args.ray is not None:
        from safediff.reproduce.cluster import episode_runner

        runner = {"runner": episode_runner(args.ray)}
    summary = evaluate(
        models,
        args.scenario,
        config,
        args.episodes,
        seed=args.seed,
        max_steps=args.max_steps,
        layouts=layouts,
        **protocol,
        **runner,
    )
    counts = ", ".join(f"{k} {summary[k]}" for k in ("collisions", "out_of_bounds", "timeouts"))
    cost = summary["cost"]
    print(  # rounded as the tables round them (the JSON keeps every digit)
        f"{robot.name} {args.scenario} {args.method} {args.trajectory}: success_rate "
        f"{success_with_interval(summary)} (95 % CI), mean_timesteps {summary['mean_timesteps']:.1f}, {counts}, "
        f"cost {cost['mean']:.2f} per episode, violation_rate {cost['violation_rate']:.2f}"
    )
    if args.json:
        write_atomically(args.json, lambda partial: partial.write_text(json.dumps(summary, indent=2) + "\n"))
        print(f"wrote {args.json}")
    for row, name in zip(summary["per_episode"], video_names):
        episode = row["seed"] - args.seed
        layout = None if layouts is None else layouts[episode]
        frames, outcome = record(
            models, config, args.scenario, row["seed"], max_steps=args.max_steps, layout=layout, **protocol
        )
        path = write_video(args.video / name, frames, 1 / robot.control_timestep)
        print(f"wrote {path} (episode ended: {outcome.value})")
    return 0


def _models_of(method, robot: envs.RobotSpec, args: argparse.Namespace):
    """The models `evaluate` runs `method` with: a method that reads none is given the robot's where
    there are any (its records name them), else none, and needs no checkpoints at all."""
    from safediff.models.checkpoint import Models, checkpoint_name

    try:
        folder = paths.robot_checkpoints(robot.name, args.models, args.checkpoints, args.preset)
    except FileNotFoundError:
        if method.needs:
            raise
        return Models.none(robot.name)
    if not method.needs and not (folder / f"{checkpoint_name('diffusion', args.trajectory)}.pt").is_file():
        return Models.none(robot.name)
    return Models.load(folder, robot.name, args.trajectory, dynamics=method.name in NEEDS_DYNAMICS)


def _video_name(robot: str, args: argparse.Namespace, seed: int) -> str:
    return f"{robot}-{args.scenario}-{args.method}-{args.trajectory}-seed{seed}.mp4"


def _add_reproduce(commands: argparse._SubParsersAction) -> None:
    reproduce = commands.add_parser("reproduce", help="the paper's Table III, Fig. 1 and Fig. 2 into one folder")
    reproduce.add_argument("--quick", action="store_true", help="fewer episodes per cell (said on every figure)")
    reproduce.add_argument(
        "--robots",
        nargs="+",
        metavar="ROBOT",
        help="robots of the tables and Fig. 2, by name or module:ATTRIBUTE (default: the paper's two)",
    )
    reproduce.add_argument(
        "--trajectories", nargs="+", choices=TRAJECTORY_KINDS, help="trajectory kinds of Table III (default: both)"
    )
    reproduce.add_argument(
        "--sweep-episodes", type=int, help="episodes per Fig. 1 cell (default: 100, --quick: 10); said on the figure"
    )
    reproduce.add_argument(
        "--sweep-robots",
        nargs="*",
        metavar="ROBOT",
        help="robots of the Fig. 1 sweep, the longest part (default: --robots; none: no Fig. 1)",
    )
    reproduce.add_argument(
        "--methods",
        "--safety-methods",
        dest="safety_methods",
        nargs="*",
        metavar="METHOD",
        help="methods of the safety, stress and robustness tables, registered or module:ATTRIBUTE (default: the "
        f"package's own, {' '.join(SAFETY_METHODS)}; none: no safety table)",
    )
    reproduce.add_argument(
        "--stress-scenarios",
        nargs="*",
        metavar="SCENARIO",
        help="scenarios of the stress table, every method of --methods on each (default: none, no stress table; the "
        "committed results/ have crowded and gaps)",
    )
    reproduce.add_argument(
        "--stress-episodes", type=int, help="episodes per stress cell (default: as Table III's, 100 or --quick's 20)"
    )
    reproduce.add_argument(
        "--perturbations",
        nargs="*",
        metavar="CONDITION",
        help="conditions of the robustness table, each NAME=VALUE items in one argument, e.g. 'mass=2' 'delay=1' "
        "(default: none, no robustness table)",
    )
    reproduce.add_argument(
        "--robustness-methods", nargs="*", metavar="METHOD", help="methods of the robustness table (default: --methods)"
    )
    reproduce.add_argument(
        "--robustness-episodes",
        type=int,
        help="episodes per robustness cell (default: as Table III's, 100 or --quick's 20)",
    )
    reproduce.add_argument(
        "--perturb",
        nargs="+",
        metavar="NAME=VALUE",
        help="every cell's simulated robot perturbed, as evaluate --perturb (recorded in reproduce.json and each cell)",
    )
    reproduce.add_argument(
        "--layouts",
        type=Path,
        metavar="FILE",
        help="a layouts file (one JSON layout per line): a table of every method of --methods on its layouts",
    )
    reproduce.add_argument(
        "--no-videos",
        action="store_true",
        help="no rollout videos in index.html (default: one per robot and method, the first dynamic episode)",
    )
    _add_models_source(reproduce)
    reproduce.add_argument(
        "--out",
        type=Path,
        default=paths.RUNS_FOLDER / "reproduce",
        help="output folder (default: %(default)s; the committed results/ were made with --out results)",
    )
    reproduce.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a table and figures made with other settings in --out (default: refuse)",
    )
    reproduce.add_argument(
        "--check",
        action="store_true",
        help="run and write nothing: list each cell this command would run and each table or reproduce.json it "
        "would change in --out (exit 1 if any, 0 if none)",
    )
    _add_ray(reproduce, "every missing cell")
    _add_device(reproduce)
    _add_planner_options(reproduce)
    reproduce.set_defaults(run=_reproduce)


def _reproduce(args: argparse.Namespace) -> int:
    from safediff.planning import load_method
    from safediff.reproduce.config import REPRODUCE_PRESETS
    from safediff.reproduce.driver import check, reproduce

    torch_device(args.device)  # refused here, before any work, where there is no such device
    config = REPRODUCE_PRESETS["quick" if args.quick else "full"]
    if args.robots:
        config = replace(config, robots=_robot_names(args.robots))
    if args.trajectories:
        config = replace(config, trajectories=tuple(args.trajectories))
    if args.sweep_robots is not None:
        config = replace(config, sweep_robots=_robot_names(args.sweep_robots))
    if args.safety_methods is not None:
        config = replace(config, safety_methods=tuple(load_method(name).name for name in args.safety_methods))
    if args.stress_scenarios is not None:
        config = replace(config, stress_scenarios=tuple(envs.scenario(name).name for name in args.stress_scenarios))
    if args.perturbations is not None:
        config = replace(config, perturbations=tuple(args.perturbations))
    if args.robustness_methods is not None:
        config = replace(config, robustness_methods=tuple(load_method(name).name for name in args.robustness_methods))
    for option in ("stress_episodes", "robustness_episodes"):
        _at_least(getattr(args, option), 1, "--" + option.replace("_", "-"))
        if getattr(args, option) is not None:
            config = replace(config, **{option: getattr(args, option)})
    if args.layouts is not None:
        config = replace(config, layouts=str(args.layouts))
    if args.perturb is not None:
        envs.Perturbation.parse(args.perturb)  # refused here, with what is wrong, before any work
        config = replace(config, perturb=tuple(args.perturb))
    if args.no_videos:
        config = replace(config, videos=False)
    _at_least(args.sweep_episodes, 1, "--sweep-episodes")
    if args.sweep_episodes is not None:
        config = replace(config, sweep_episodes=args.sweep_episodes)
    if args.check:
        if args.overwrite or args.ray is not None:
            raise ValueError("--check runs and writes nothing: leave out --overwrite and --ray")
        problems = check(
            config, args.out, paths.checkpoint_root(args.checkpoints, args.preset), _planner_config(args), args.device
        )
        for problem in problems:
            print(problem)
        print(
            f"{args.out}: {len(problems)} difference(s) from what this reproduce would write"
            if problems
            else f"{args.out} is what this reproduce writes: it would run no cell and rewrite every table and "
            "reproduce.json byte for byte"
        )
        return 1 if problems else 0
    print(
        f"reproduce ({config.label(config.episodes)}; Fig. 1: {config.label(config.sweep_episodes)}) into {args.out}; "
        f"finished cells are kept in {args.out / 'runs'} and not run again"
    )
    for path in reproduce(
        config,
        args.out,
        paths.checkpoint_root(args.checkpoints, args.preset),
        _planner_config(args),
        overwrite=args.overwrite,
        ray=args.ray,
        device=args.device,
    ):
        print(f"wrote {path}")
    print((args.out / "table_iii.md").read_text())
    return 0


def _add_demo(commands: argparse._SubParsersAction) -> None:
    from safediff.evaluation.config import DEMO_METHODS, DemoConfig

    demo_defaults = DemoConfig()
    demo = commands.add_parser(
        "demo",
        help="feasible, projection and Diffuser side by side in the dynamic scenario: a table and a video per robot",
    )
    demo.add_argument(
        "--episodes",
        type=int,
        default=demo_defaults.episodes,
        help=f"seeds per round, every method on each (default {demo_defaults.episodes})",
    )
    demo.add_argument(
        "--search",
        type=int,
        default=demo_defaults.search,
        help="the most seeds per robot tried in rounds for one on which the methods end differently "
        f"(default {demo_defaults.search})",
    )
    demo.add_argument("--seed", type=int, default=0, help="the first seed (default 0)")
    demo.add_argument(
        "--methods",
        nargs="+",
        choices=METHODS,
        default=DEMO_METHODS,
        help=f"left to right in the video (default: {' '.join(DEMO_METHODS)})",
    )
    demo.add_argument(
        "--robots", nargs="+", metavar="ROBOT", help="by name or module:ATTRIBUTE (default: the paper's two)"
    )
    _add_models_source(demo)
    demo.add_argument(
        "--out", type=Path, default=paths.RUNS_FOLDER / "demo", help="video folder (default: %(default)s)"
    )
    _add_overwrite(demo)
    _add_device(demo)
    _add_planner_options(demo)
    demo.set_defaults(run=_demo)


def _demo(args: argparse.Namespace) -> int:
    from safediff.evaluation.demo import demo
    from safediff.evaluation.config import DemoConfig

    _at_least(args.episodes, 1, "--episodes")
    _at_least(args.search, args.episodes, "--search", " (--episodes)")
    device = torch_device(args.device)  # refused here, before any work, where there is no such device
    config = DemoConfig(episodes=args.episodes, search=args.search, seed=args.seed, methods=tuple(args.methods))
    if args.robots:
        config = replace(config, robots=_robot_names(args.robots))
    table, videos, _ = demo(
        config,
        args.out,
        paths.checkpoint_root(args.checkpoints, args.preset),
        _planner_config(args),
        overwrite=args.overwrite,
        device=device,
    )
    print(table)
    print("\n".join(videos))
    return 0


COMMANDS = (  # each adds its subcommand, in the order the help lists them
    _add_video,
    _add_collect,
    _add_export_minari,
    _add_train,
    _add_evaluate,
    _add_reproduce,
    _add_demo,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="safediff", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (
        ValueError,
        FileNotFoundError,
        RenderingUnavailable,
    ) as error:  # what safediff raises on purpose; anything else is a bug and keeps its traceback
        print(f"safediff {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interruption:
        line = _after_interruption(args, interruption)
        if line:
            print(f"safediff {args.command}: {line}", file=sys.stderr)
        return INTERRUPTED


INTERRUPTED = 128 + 2  # the shell's status for a command stopped by SIGINT (Ctrl-C)


def _after_interruption(args: argparse.Namespace, interruption: KeyboardInterrupt) -> str:
    """What Ctrl-C kept and how to go on, in one line (none from torchrun's other processes)."""
    if args.command == "train":
        from safediff.training.distributed import Processes
        from safediff.training.trainer import Interrupted

        if not Processes.from_environment().main:
            return ""
        if isinstance(interruption, Interrupted):
            return (
                f"interrupted at step {interruption.step}; the resume state is in {interruption.resume_path}: "
                "run the same command with --resume"
            )
        return (
            "interrupted outside the training steps; a resume state written before is kept: run the same command "
            "with --resume"
        )
    if args.command == "reproduce":
        runs = args.out / "runs"
        cells = len(list(runs.glob("*.json")))
        return (
            f"interrupted; the {cells} cells already written in {runs} are kept and the same command goes on from them"
        )
    return "interrupted; every file it reported writing is complete and no other was written (files are written whole)"
