"""The `safediff` command line: one entry point, one subcommand per job.

The parser of a subcommand is built only when that subcommand is given, and from light modules
(the registries and settings, no torch, mediapy, matplotlib or dm_control), so that `--help`, an
argument error and `--version` answer at once; what a subcommand does is in `safediff.commands`,
which imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, get_args, get_type_hints

from safediff import __version__, paths
from safediff.config import MODEL_KINDS, PREDICTIONS, PRESETS, TRAJECTORY_KINDS
from safediff.devices import DEVICE_HELP, DEVICES

MINARI_ID_HELP = (
    "the Minari dataset's id (default: safediff/<robot>/random-v0); it is written where Minari keeps datasets "
    "($MINARI_DATASETS_PATH, else ~/.minari/datasets)"
)
CHECKPOINT_ROOT_HELP = (
    f"folder with one checkpoint folder per robot (default: ${paths.CHECKPOINTS_VARIABLE}, else the shipped models)"
)


def _robot_help() -> str:
    import envs

    return (
        f"a registered robot ({', '.join(sorted(envs.ROBOTS))}), one from an installed package's "
        f"'{envs.registry.ENTRY_POINT_GROUP}' entry point, or module:ATTRIBUTE naming a RobotSpec in a module "
        "importable from the working folder"
    )


def _scenario_help() -> str:
    import envs

    return (
        f"a registered scenario ({', '.join(envs.SCENARIOS)}) or one of yours as module:ATTRIBUTE, importable "
        "from the working folder (default: %(default)s)"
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


def _add_planner_options(parser: argparse.ArgumentParser, method: bool = False) -> None:
    """One option per planner setting, its type, default, help and choices those of its dataclass
    field, grouped as the settings are. `method`: the method's option too (evaluate's; reproduce
    and demo run several methods, chosen by their own options)."""
    from safediff.planning.config import PlannerConfig, setting_groups
    from safediff.planning.methods import methods_help

    for group, (owner, settings) in setting_groups().items():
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


def _add_video(video: argparse.ArgumentParser) -> None:
    from envs.policies import POLICIES

    video.add_argument("--robot", default="point_mass", help=_robot_help())
    video.add_argument("--scenario", default="dynamic", help=_scenario_help())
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


def _add_collect(collect: argparse.ArgumentParser) -> None:
    from envs.exploration import RECIPES
    from safediff.data import minari

    collect.add_argument("--robot", required=True, help=_robot_help())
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
    collect.add_argument(
        "--exploration",
        type=_exploration,
        metavar="RECIPE[,NAME=VALUE...]",
        help=f"the action noise: one of {', '.join(RECIPES)}, with its parameters, e.g. 'held,hold=5', "
        "'pink,scale=0.3', 'uniform,controls=all' (default: the robot's; the paper's uniform actions for the "
        "paper's robots); the coverage of the data is printed and written beside them",
    )
    _add_overwrite(collect)


def _exploration(text: str):
    from envs import Exploration

    try:
        return Exploration.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _add_inspect(inspect: argparse.ArgumentParser) -> None:
    inspect.add_argument(
        "dataset", help="an .npz file from `safediff collect`, or the id of a Minari dataset made by safediff"
    )
    inspect.add_argument(
        "--out",
        type=Path,
        help="where to write STEM.coverage.json and STEM.coverage.png (default: beside an .npz file; "
        "runs/coverage/<id> for a Minari dataset)",
    )
    _add_overwrite(inspect)


def _add_export_minari(export: argparse.ArgumentParser) -> None:
    export.add_argument("dataset", type=Path, help="an .npz file from `safediff collect`")
    export.add_argument("--id", help=MINARI_ID_HELP)
    _add_overwrite(export)


def _add_train(train: argparse.ArgumentParser) -> None:
    train.add_argument("model", choices=MODEL_KINDS)
    train.add_argument("--robot", required=True, help=_robot_help())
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


def _add_evaluate(evaluate: argparse.ArgumentParser) -> None:
    evaluate.add_argument("--robot", required=True, help=_robot_help())
    evaluate.add_argument("--scenario", default="dynamic", help=_scenario_help())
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


def _add_reproduce(reproduce: argparse.ArgumentParser) -> None:
    from safediff.reproduce.config import SAFETY_METHODS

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


def _add_demo(demo: argparse.ArgumentParser) -> None:
    from safediff.evaluation.config import DEMO_METHODS, DemoConfig
    from safediff.planning.methods import METHODS

    demo_defaults = DemoConfig()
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


# Each subcommand: its one-line help and what adds its options, in the order the help lists them.
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None]]] = {
    "video": ("record one episode of a model-free policy, to see the benchmark", _add_video),
    "collect": ("collect offline data from random actions, and say what they cover", _add_collect),
    "inspect": ("what a dataset covers: displacement, speeds, saturated controls, the inverse dynamics", _add_inspect),
    "export-minari": ("write an .npz dataset as a Minari dataset", _add_export_minari),
    "train": (
        "train a diffusion, value, inverse-dynamics or forward dynamics model, or distil the guided sampler into "
        "one network pass",
        _add_train,
    ),
    "evaluate": ("closed-loop evaluation of the planner (episodes batched together)", _add_evaluate),
    "reproduce": ("the paper's Table III, Fig. 1 and Fig. 2 into one folder", _add_reproduce),
    "demo": (
        "feasible, projection and Diffuser side by side in the dynamic scenario: a table and a video per robot",
        _add_demo,
    ),
}


def build_parser(full: tuple[str, ...] | None = None) -> argparse.ArgumentParser:
    """The parser, with every option of the subcommands in `full` (default: all of them) and the others
    by name and help alone."""
    parser = argparse.ArgumentParser(prog="safediff", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subcommands = parser.add_subparsers(dest="command", required=True)
    for name, (summary, add_options) in COMMANDS.items():
        command = subcommands.add_parser(name, help=summary)
        if full is None or name in full:
            add_options(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    given = next((argument for argument in argv if not argument.startswith("-")), None)  # the subcommand
    args = build_parser(full=(given,) if given in COMMANDS else ()).parse_args(argv)
    from envs._gl import RenderingUnavailable
    from safediff import commands

    try:
        return commands.RUNNERS[args.command](args)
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
