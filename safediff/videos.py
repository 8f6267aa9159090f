"""Rollout videos of the planner in the style of the paper's Fig. 3: at every control step the
batch of sampled plans (blue), the executed plan (red), the obstacles (green), the goal and
the robot's trail; optionally two methods side by side on the same seed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

import envs
from envs.render import Markers, Polyline
from envs.video import record_episode, write_video
from safediff.checkpoint import Models
from safediff.planning import PlannerConfig, Policy

PLAN_RGBA = (0.2, 0.4, 0.9, 0.45)
CHOSEN_RGBA = (0.9, 0.1, 0.1, 0.95)


def plan_overlays(policy: Policy, robot: envs.RobotSpec) -> list:
    """The last batch of plans as lines in the robot's plane, the executed one on top."""
    last = policy.last
    if last is None:
        return []
    positions = last.plans[0][..., list(robot.position_indices)]
    chosen = int(last.chosen[0])
    lines = [Polyline(p, PLAN_RGBA, 0.012) for i, p in enumerate(positions) if i != chosen]
    return [*lines, Polyline(positions[chosen], CHOSEN_RGBA, 0.022), Markers(positions[chosen][-1:], CHOSEN_RGBA, 0.05)]


def record(
    models: Models,
    config: PlannerConfig,
    scenario: str,
    seed: int,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
    progress: bool = False,
):
    """Frames and outcome of one planned episode (episode seed and planner seed `seed`), the
    same episode as `safediff.evaluate.run_episodes` runs for that seed."""
    env = envs.load(models.robot.name, scenario, task_kwargs={"random": seed, "max_steps": max_steps})
    policy = Policy(models, config, seed=seed)
    return record_episode(
        env, policy.act, width, height, overlays=lambda: plan_overlays(policy, models.robot), progress=progress
    )


def side_by_side(left: list[np.ndarray], right: list[np.ndarray]) -> list[np.ndarray]:
    """Two recordings in one frame; the shorter holds its last frame."""
    length = max(len(left), len(right))
    pad = lambda frames: frames + [frames[-1]] * (length - len(frames))  # noqa: E731
    gap = np.full((left[0].shape[0], 8, 3), 255, dtype=np.uint8)
    return [np.concatenate([a, gap, b], axis=1) for a, b in zip(pad(left), pad(right))]


def comparison(
    models: Models,
    config: PlannerConfig,
    scenario: str,
    seed: int,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
) -> tuple[list[np.ndarray], str, str]:
    """Frames of projection (left) and the Diffuser baseline (right) on the same seed, and their outcomes."""
    projected, outcome_projected = record(
        models, replace(config, method="projection"), scenario, seed, width, height, max_steps
    )
    baseline, outcome_baseline = record(
        models, replace(config, method="diffuser"), scenario, seed, width, height, max_steps
    )
    return side_by_side(projected, baseline), outcome_projected.value, outcome_baseline.value


def write_comparison(
    models: Models, config: PlannerConfig, scenario: str, seed: int, path: Path, width: int = 480, height: int = 360
) -> tuple[Path, str, str]:
    """`comparison` written as one video."""
    frames, outcome_projected, outcome_baseline = comparison(models, config, scenario, seed, width, height)
    return write_video(path, frames, 1 / models.robot.control_timestep), outcome_projected, outcome_baseline
