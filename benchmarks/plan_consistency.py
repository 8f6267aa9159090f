"""Diagnostic for issue 10: do a state-action (w/o ID) model's plans start where the robot is, and
does their first action, which the robot executes, lead where the plan goes?

First control step (K denoising levels from noise, no safety stage, 8 episodes x B plans): the
median length of the plans' first position step against their later steps, and how far the
plan's second position is from where its first action takes its first state under the robot's
equations (`safediff.models.errors.first_step_gaps`). Then whole episodes with the default planner: their
outcomes and the share of executed actions within 2 % of a limit of the action set, per action
coordinate. `--swap` runs the episodes again executing the action the learned inverse dynamics
reads off the chosen plan's first two states (an instrument: whether the plan's states are
right and its own action is not).

    python benchmarks/plan_consistency.py --robot quadrotor2d --episodes 10
    python benchmarks/plan_consistency.py --robot point_mass --scenario dynamic --episodes 60 --swap
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import envs
from safediff.models.checkpoint import Checkpoint, Models
from safediff.evaluation.episodes import run_episodes, summarise
from safediff.models.errors import first_step_gaps
from safediff.paths import robot_checkpoints
from safediff.planning import Planner, PlannerConfig, selection


def first_step(models: Models) -> str:
    seeds = list(range(8))
    planner = Planner(models, PlannerConfig(method="diffuser"), seeds)
    planner.act(
        [envs.load(models.robot.name, "empty", task_kwargs={"random": s}).reset().observation for s in seeds], seeds
    )
    plans = planner.last.plans.reshape(-1, *planner.last.plans.shape[2:])
    steps = np.linalg.norm(np.diff(plans[:, :, list(models.robot.position_indices)], axis=1), axis=2)
    gaps = first_step_gaps(models.robot, plans)
    return (
        f"first control step, {len(plans)} plans: position step median {np.median(steps[:, 0]):.3f} m first, "
        f"{np.median(steps[:, 1:]):.3f} m later; "
        f"plan's second position from where its first action leads: median {np.median(gaps):.3f} m, p90 "
        f"{np.percentile(gaps, 90):.3f} m"
    )


def episodes(models: Models, scenario: str, count: int, inverse: Checkpoint | None) -> str:
    """Outcomes of `count` episodes (seeds 100 on), recording every executed action."""
    executed, original_init, original_call = [], selection.FirstAction.__init__, selection.FirstAction.__call__

    def init(self, robot, _inverse, normaliser):
        original_init(
            self, robot, inverse.network() if inverse else None, inverse.normaliser if inverse else normaliser
        )

    def call(self, *args, **kwargs):
        executed.append(original_call(self, *args, **kwargs))
        return executed[-1]

    selection.FirstAction.__init__, selection.FirstAction.__call__ = init, call
    try:
        summary = summarise(
            run_episodes(models, scenario, PlannerConfig(), count, seed=100, progress=True), models.robot.episode_steps
        )
    finally:
        selection.FirstAction.__init__, selection.FirstAction.__call__ = original_init, original_call
    actions = models.robot.actions
    rotated, margin = np.concatenate(executed) @ actions.matrix.T, 0.02 * (actions.high - actions.low)
    at_limit = ((rotated <= actions.low + margin) | (rotated >= actions.high - margin)).mean(axis=0)
    label = "the inverse dynamics' action (instrument)" if inverse else "the plan's own first action"
    return (
        f"{scenario}, seeds 100-{99 + count}, executing {label}: success {summary['success_rate']:.2f}, collisions "
        f"{summary['collisions']}, "
        f"out of bounds {summary['out_of_bounds']}, timeouts {summary['timeouts']}, mean timesteps "
        f"{summary['mean_timesteps']:.1f}; "
        "executed actions within 2 % of a limit, per action coordinate: "
        f"{', '.join(f'{100 * v:.1f} %' for v in at_limit)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", choices=sorted(envs.ROBOTS), default="quadrotor2d")
    parser.add_argument(
        "--models", type=Path, metavar="FOLDER", help="the robot's checkpoint folder (default: the shipped models)"
    )
    parser.add_argument("--scenario", default="empty")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--swap", action="store_true", help="also execute the inverse dynamics' reading of each plan")
    args = parser.parse_args()
    folder = robot_checkpoints(args.robot, args.models)
    models = Models.load(folder, args.robot, "states-actions")
    print(f"{args.robot}, state-action model of {models.diffusion.step} steps")
    print(first_step(models))
    print(episodes(models, args.scenario, args.episodes, None))
    if args.swap:
        print(
            episodes(
                models,
                args.scenario,
                args.episodes,
                Checkpoint.load(folder / "inverse-dynamics.pt", kind="inverse-dynamics", robot=args.robot),
            )
        )


if __name__ == "__main__":
    main()
