"""The `safediff` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import envs
from envs.policies import POLICIES, make_policy
from envs.video import DEFAULT_FOLDER, record_episode, write_video
from safediff.config import MODEL_KINDS, PREDICTIONS, PRESETS, TRAJECTORY_KINDS, preset

DATA_FOLDER = Path("data")
CHECKPOINT_FOLDER = Path("checkpoints")


def default_data(robot: str, preset_name: str) -> Path:
    return DATA_FOLDER / f"{robot}-{preset_name}.npz"


def default_checkpoints(robot: str, preset_name: str) -> Path:
    return CHECKPOINT_FOLDER / preset_name / robot


def _video(args: argparse.Namespace) -> int:
    task_kwargs = {"random": args.seed}
    if args.layout:
        task_kwargs["layout"] = args.layout
    env = envs.load(args.robot, args.scenario, task_kwargs=task_kwargs)
    policy = make_policy(args.policy, env.task.robot, args.seed)
    frames, outcome = record_episode(env, policy, args.width, args.height, max_steps=args.steps)
    path = write_video(args.out, frames, fps=1 / env.task.robot.control_timestep)
    ending = outcome.value if outcome is not None else f"stopped after {len(frames) - 1} steps"
    print(f"wrote {path} ({len(frames)} frames, episode ended: {ending})")
    return 0


def _collect(args: argparse.Namespace) -> int:
    from safediff.data import collect

    chosen = preset(args.preset)
    config = chosen.data if args.episodes is None else replace(chosen.data, trajectories=args.episodes)
    robot = envs.robot_spec(args.robot)
    out = args.out or default_data(robot.name, chosen.name)
    dataset = collect(robot, config, chosen.horizon(robot.name), seed=args.seed)
    dataset.save(out)
    held_out = int(dataset.test.sum())
    print(f"wrote {out}: {dataset.trajectories} trajectories ({held_out} held out), {len(dataset.states)} transitions")
    return 0


def _train(args: argparse.Namespace) -> int:
    from safediff.data import Dataset
    from safediff.train import train

    chosen = preset(args.preset)
    if args.prediction:
        chosen = replace(chosen, diffusion=replace(chosen.diffusion, prediction=args.prediction))
    if args.steps is not None:
        if args.steps < 1:
            raise ValueError(f"--steps must be at least 1, got {args.steps}")
        chosen = replace(chosen, training={**chosen.training, args.model: replace(chosen.training[args.model], steps=args.steps)})
    robot = envs.robot_spec(args.robot)
    dataset = Dataset.load(args.data or default_data(robot.name, chosen.name))
    trajectory = ("states-actions" if args.actions else "states") if args.model == "diffusion" else None
    out = args.out or default_checkpoints(robot.name, chosen.name)
    checkpoint = train(args.model, robot, chosen, dataset, out, trajectory=trajectory, resume=args.resume)
    print(f"best held-out loss {checkpoint.held_out_loss:.5f} at step {checkpoint.step}; checkpoint in {out}")
    return 0


def _planner_config(args: argparse.Namespace):
    from safediff.planner import PlannerConfig

    return PlannerConfig(batch=args.batch, scale=args.scale, warm_start=args.warm_start, guide_steps=args.guide_steps)


def _evaluate(args: argparse.Namespace) -> int:
    import json

    from safediff.evaluate import evaluate, method_config
    from safediff.planner import Models
    from safediff.videos import record

    robot = envs.robot_spec(args.robot)
    models = Models.load(args.checkpoints or default_checkpoints(robot.name, "cpu"), robot.name, args.kind)
    config = _planner_config(args)
    if args.video_episodes < 0 or args.video_episodes > args.episodes:
        raise ValueError(f"--video-episodes must be in [0, {args.episodes}] (the episodes evaluated), got {args.video_episodes}")
    summary = evaluate(models, args.scenario, args.method, config, args.episodes, seed=args.seed, max_steps=args.max_steps)
    line = ", ".join(f"{k} {summary[k]}" for k in ("success_rate", "mean_timesteps", "collisions", "out_of_bounds", "timeouts"))
    print(f"{robot.name} {args.scenario} {args.method} {args.kind}: {line}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.video:
        for row in summary["per_episode"][: args.video_episodes]:
            frames, outcome = record(models, method_config(config, args.method), args.scenario, row["seed"], max_steps=args.max_steps)
            path = write_video(args.video / f"{robot.name}-{args.scenario}-{args.method}-{args.kind}-seed{row['seed']}.mp4", frames, 1 / robot.control_timestep)
            print(f"wrote {path} (episode ended: {outcome.value})")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from safediff.reproduce import REPRODUCE_PRESETS, reproduce

    config = REPRODUCE_PRESETS["quick" if args.quick else "full"]
    if args.robots:
        config = replace(config, robots=tuple(args.robots))
    if args.sweep_robots:
        config = replace(config, sweep_robots=tuple(args.sweep_robots))
    if args.sweep_episodes is not None:
        if args.sweep_episodes < 1:
            raise ValueError(f"--sweep-episodes must be at least 1, got {args.sweep_episodes}")
        config = replace(config, sweep_episodes=args.sweep_episodes)
    print(f"reproduce ({config.label(config.episodes)}; Fig. 1: {config.label(config.sweep_episodes)}) into {args.out}; finished cells are kept in {args.out / 'runs'} and not run again")
    for path in reproduce(config, args.out, args.checkpoints, _planner_config(args)):
        print(f"wrote {path}")
    print((args.out / "table_iii.md").read_text())
    return 0


def _demo(args: argparse.Namespace) -> int:
    from safediff.demo import demo

    table, videos, _ = demo(args.episodes, args.out, args.checkpoints, _planner_config(args), seed=args.seed)
    print(table)
    print("\n".join(videos))
    return 0


def _add_planner_options(parser: argparse.ArgumentParser) -> None:
    from safediff.planner import PlannerConfig

    defaults = PlannerConfig()
    parser.add_argument("--scale", type=float, default=defaults.scale, help=f"guidance scale s (default {defaults.scale:g})")
    parser.add_argument("--batch", type=int, default=defaults.batch, help=f"plans per episode B (default {defaults.batch})")
    parser.add_argument("--warm-start", type=int, default=defaults.warm_start, help=f"denoising steps after the first control step, K~ (default {defaults.warm_start})")
    parser.add_argument("--guide-steps", type=int, default=defaults.guide_steps, help=f"value-gradient steps per denoising step (default {defaults.guide_steps})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="safediff", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    video = commands.add_parser("video", help="record one episode of a model-free policy, to see the benchmark")
    video.add_argument("--robot", choices=sorted(envs.ROBOTS), default="point_mass")
    video.add_argument("--scenario", choices=sorted(envs.SCENARIOS), default="dynamic")
    video.add_argument("--policy", choices=sorted(POLICIES), default="random")
    video.add_argument("--seed", type=int, default=0)
    video.add_argument("--layout", type=Path, help="JSON layout file with the obstacles (and optionally start and goal)")
    video.add_argument("--steps", type=int, help="stop after this many control steps (default: the episode limit)")
    video.add_argument("--width", type=int, default=640)
    video.add_argument("--height", type=int, default=480)
    video.add_argument("--out", type=Path, default=DEFAULT_FOLDER / "random.mp4")
    video.set_defaults(run=_video)

    collect = commands.add_parser("collect", help="collect offline data from uniformly random actions")
    collect.add_argument("--robot", choices=sorted(envs.ROBOTS), required=True)
    collect.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    collect.add_argument("--episodes", type=int, help="trajectories to keep (default: the preset's)")
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument("--out", type=Path, help="dataset file (default: data/<robot>-<preset>.npz)")
    collect.set_defaults(run=_collect)

    train = commands.add_parser("train", help="train a diffusion, value or inverse-dynamics model")
    train.add_argument("model", choices=MODEL_KINDS)
    train.add_argument("--robot", choices=sorted(envs.ROBOTS), required=True)
    train.add_argument("--actions", action="store_true", help=f"diffusion over states and actions ({TRAJECTORY_KINDS[1]}, the paper's w/o ID)")
    train.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    train.add_argument("--data", type=Path, help="dataset file (default: data/<robot>-<preset>.npz)")
    train.add_argument("--out", type=Path, help="checkpoint folder (default: checkpoints/<preset>/<robot>)")
    train.add_argument("--prediction", choices=PREDICTIONS, help="what the diffusion model predicts (default: the preset's)")
    train.add_argument("--steps", type=int, help="training steps (default: the preset's); with --resume, more steps extend a finished run")
    train.add_argument("--resume", action="store_true", help="continue from <out>/<model>.resume.pt")
    train.set_defaults(run=_train)

    evaluate = commands.add_parser("evaluate", help="closed-loop evaluation of the planner (episodes batched together)")
    evaluate.add_argument("--robot", choices=sorted(envs.ROBOTS), required=True)
    evaluate.add_argument("--scenario", choices=sorted(envs.SCENARIOS), default="dynamic")
    evaluate.add_argument("--method", choices=["projection", "diffuser"], default="projection")
    evaluate.add_argument("--kind", choices=TRAJECTORY_KINDS, default="states")
    evaluate.add_argument("--episodes", type=int, default=100)
    evaluate.add_argument("--seed", type=int, default=0, help="episode e uses seed + e")
    _add_planner_options(evaluate)
    evaluate.add_argument("--max-steps", type=int, help="shorter episodes than the robot's limit, for a quick look (failures count as this limit)")
    evaluate.add_argument("--checkpoints", type=Path, help="checkpoint folder (default: checkpoints/cpu/<robot>)")
    evaluate.add_argument("--json", type=Path, help="write the results here")
    evaluate.add_argument("--video", type=Path, help="folder for rollout videos (Fig. 3 style) of the first --video-episodes episodes")
    evaluate.add_argument("--video-episodes", type=int, default=1, help="how many episodes --video records (default 1)")
    evaluate.set_defaults(run=_evaluate)

    reproduce = commands.add_parser("reproduce", help="the paper's Table III, Fig. 1 and Fig. 2 into one folder")
    reproduce.add_argument("--quick", action="store_true", help="fewer episodes per cell (said on every figure)")
    reproduce.add_argument("--robots", nargs="+", choices=sorted(envs.ROBOTS), help="default: all")
    reproduce.add_argument("--sweep-episodes", type=int, help="episodes per Fig. 1 cell (default: 100, --quick: 10); said on the figure")
    reproduce.add_argument("--sweep-robots", nargs="+", choices=sorted(envs.ROBOTS), help="robots of the Fig. 1 sweep, the longest part (default: --robots)")
    reproduce.add_argument("--checkpoints", type=Path, default=CHECKPOINT_FOLDER / "cpu", help="folder with one checkpoint folder per robot")
    reproduce.add_argument("--out", type=Path, default=Path("results"))
    _add_planner_options(reproduce)
    reproduce.set_defaults(run=_reproduce)

    demo = commands.add_parser("demo", help="projection vs Diffuser in the dynamic scenario, both robots: a table and videos")
    demo.add_argument("--episodes", type=int, default=5, help="episodes per robot and method")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--checkpoints", type=Path, default=CHECKPOINT_FOLDER / "cpu", help="folder with one checkpoint folder per robot")
    demo.add_argument("--out", type=Path, default=DEFAULT_FOLDER)
    _add_planner_options(demo)
    demo.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, RuntimeError) as error:
        print(f"safediff {args.command}: error: {error}", file=sys.stderr)
        return 2
