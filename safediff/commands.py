"""What each subcommand of the `safediff` command line does, given the options `safediff.cli` parsed.

Each imports what it needs when it runs, so that one subcommand waits for no other's libraries.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import envs
from envs.policies import make_policy
from envs.files import write_atomically
from safediff import paths
from safediff.data import minari
from safediff.config import preset
from safediff.devices import torch_device
from safediff.planning.config import PlannerConfig, setting_groups
from safediff.planning.methods import NEEDS_DYNAMICS

VIDEO_SUFFIXES = (".mp4", ".gif")


def _robot_names(robots: list[str]) -> tuple[str, ...]:
    """Registered names of robots given by name, entry point or module:ATTRIBUTE (registering them)."""
    return tuple(envs.robot_spec(robot).name for robot in robots)


def _at_least(value: int | None, low: int, option: str, why: str = "") -> None:
    if value is not None and value < low:
        raise ValueError(f"{option} must be at least {low}{why}, got {value}")


def _planner_config(args: argparse.Namespace) -> PlannerConfig:
    """The planner's configuration from the planner options `safediff.cli` gave (the method where there is one)."""
    names = [setting.name for _, settings in setting_groups().values() for setting in settings]
    return PlannerConfig().with_settings(**{name: getattr(args, name) for name in names if hasattr(args, name)})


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


def _collect(args: argparse.Namespace) -> int:
    from safediff.data.dataset import collect

    chosen = preset(args.preset)
    _at_least(args.trajectories, 1, "--trajectories")
    config = chosen.data if args.trajectories is None else replace(chosen.data, trajectories=args.trajectories)
    config = config if args.exploration is None else replace(config, exploration=args.exploration)
    robot = envs.robot_spec(args.robot)
    if args.format == "minari":
        if args.out:
            raise ValueError("--out names an .npz file; a Minari dataset is named with --id")
        dataset_id = minari.check_id(args.id, robot.name, args.overwrite)
        stem = _coverage_stem(dataset_id)
    else:
        out = paths.check_output_file(
            args.out or paths.default_data(robot.name, chosen.name), "dataset", args.overwrite, (".npz",)
        )
        stem = out.with_suffix("")
    _check_coverage_files(stem, args.overwrite)
    dataset = collect(robot, config, chosen.horizon(robot), seed=args.seed)
    held_out = int(dataset.test.sum())
    if args.format == "minari":
        where = f"Minari dataset {minari.export(dataset, dataset_id, args.overwrite)}"
    else:
        where = dataset.save(out)
    print(
        f"wrote {where}: {dataset.trajectories} trajectories ({held_out} held out), {len(dataset.states)} transitions"
    )
    _report_coverage(dataset, robot, stem)
    return 0


def _coverage_stem(dataset_id: str) -> Path:
    return paths.RUNS_FOLDER / "coverage" / dataset_id.replace("/", "-")


def _check_coverage_files(stem: Path, overwrite: bool) -> None:
    from safediff.data.coverage import coverage_files

    for path in coverage_files(stem):
        paths.check_output_file(path, "coverage file", overwrite)


def _report_coverage(dataset, robot: envs.RobotSpec, stem: Path) -> None:
    from safediff.data.coverage import coverage, write

    found = coverage(dataset, robot)
    print(found.summary())
    print("wrote " + " and ".join(map(str, write(found, stem))))


def _inspect(args: argparse.Namespace) -> int:
    from safediff.data.dataset import Dataset

    given = Path(args.dataset)
    if given.suffix == ".npz" or given.exists():
        dataset, default_stem = Dataset.load(given), given.with_suffix("")
    else:
        dataset, default_stem = minari.load(args.dataset), _coverage_stem(args.dataset)
    stem = default_stem if args.out is None else args.out
    _check_coverage_files(stem, args.overwrite)
    _report_coverage(dataset, envs.robot_spec(dataset.robot), stem)
    return 0


def _export_minari(args: argparse.Namespace) -> int:
    from safediff.data.dataset import Dataset

    minari.require_minari()
    dataset = Dataset.load(args.dataset)
    dataset_id = minari.export(dataset, args.id, args.overwrite)
    print(f"wrote Minari dataset {dataset_id} ({dataset.trajectories} episodes) from {args.dataset}")
    return 0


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


def _protocol(args: argparse.Namespace) -> dict:
    """`evaluate`'s protocol options from the command line's."""
    return {"terminate_on_collision": args.terminate_on_collision, "perturb": envs.Perturbation.parse(args.perturb)}


def _evaluate(args: argparse.Namespace) -> int:
    import json

    from envs.video import write_video
    from safediff.evaluation.episodes import evaluate, failures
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
    failed = failures(summary)
    if failed:
        print(f"{len(failed)} of {summary['episodes']} episodes failed:\n  " + "\n  ".join(failed))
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


RUNNERS = {
    "video": _video,
    "collect": _collect,
    "inspect": _inspect,
    "export-minari": _export_minari,
    "train": _train,
    "evaluate": _evaluate,
    "reproduce": _reproduce,
    "demo": _demo,
}
