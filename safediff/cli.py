"""The `safediff` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import envs
from envs.policies import POLICIES, make_policy
from envs.video import DEFAULT_FOLDER, record_episode, write_video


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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, RuntimeError) as error:
        print(f"safediff {args.command}: error: {error}", file=sys.stderr)
        return 2
