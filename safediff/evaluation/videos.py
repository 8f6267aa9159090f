"""Rollout videos of the planner in the style of the paper's Fig. 3: at every control step the
batch of sampled plans (blue), the executed plan (red), the obstacles (green), the goal and
the robot's trail; captioned, and several methods side by side on the same seed.

An episode run in a batched evaluation with `trace=True` is drawn again from its trace
(`trace_frames`), so its video is that very episode; `record` runs one episode on its own.
"""

from __future__ import annotations

import numpy as np

import envs
from envs.render import Markers, Overlay, Polyline
from envs.video import caption_episode, record_episode, replay_episode
from safediff.models.checkpoint import Models
from safediff.evaluation.episodes import EpisodeResult, episode_environment, task_options
from safediff.planning import PlannerConfig, Policy
from safediff.planning.base import bind_environments

PLAN_RGBA = (0.2, 0.4, 0.9, 0.45)
CHOSEN_RGBA = (0.9, 0.1, 0.1, 0.95)
PANEL_GAP = 8  # white pixels between side-by-side panels


def plan_overlays(positions: np.ndarray, chosen: int) -> list[Overlay]:
    """A batch of plans' positions (B, H, 2) as lines in the robot's plane, the executed one on top;
    none where the planner gave no plans (an outside planner's are NaN)."""
    if not np.all(np.isfinite(positions)):
        return []
    lines = [Polyline(p, PLAN_RGBA, 1.5) for i, p in enumerate(positions) if i != chosen]
    return [*lines, Polyline(positions[chosen], CHOSEN_RGBA, 3.0), Markers(positions[chosen][-1:], CHOSEN_RGBA, 0.05)]


def _last_plans(policy: Policy, robot: envs.RobotSpec) -> list[Overlay]:
    last = policy.last
    if last is None:
        return []
    return plan_overlays(last.plans[0][..., list(robot.position_indices)], int(last.chosen[0]))


def record(
    models: Models,
    config: PlannerConfig,
    scenario: str,
    seed: int,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
    progress: bool = False,
    layout: envs.Layout | None = None,
    terminate_on_collision: bool = True,
    perturb: envs.Perturbation = envs.Perturbation(),
):
    """Frames and outcome of one planned episode (episode seed and planner seed `seed`, on `layout`
    where given, under the protocol's options), the same episode as
    `safediff.evaluation.episodes.run_episodes` runs for that seed, captioned with the method."""
    options = task_options(terminate_on_collision, perturb)
    env = episode_environment(
        models.robot.name, scenario, seed, max_steps=max_steps, layout=layout, task_options=options
    )
    policy = Policy(models, config, seed=seed)
    bind_environments(policy.planner, [env])
    frames, outcome = record_episode(
        env, policy.act, width, height, overlays=lambda: _last_plans(policy, models.robot), progress=progress
    )
    ending = outcome.value if outcome is not None else "stopped"
    return caption_episode(frames, config.method, seed, ending), outcome


def trace_frames(
    robot: str,
    scenario: str,
    result: EpisodeResult,
    label: str,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
    progress: bool = True,
) -> list[np.ndarray]:
    """The frames of an episode evaluated with `trace=True`, drawn from its trace and captioned
    with `label`, its seed, the control step and how it ended. Frame k shows the plans of step k - 1,
    the ones that brought the robot there, as `record` does."""
    trace = result.trace
    if trace is None:
        raise ValueError(f"episode {result.seed} was run without trace=True; its video cannot be drawn")
    overlays = [[], *(plan_overlays(p, c) for p, c in zip(trace.plans, trace.chosen))]
    env = episode_environment(robot, scenario, result.seed, max_steps=max_steps)
    frames = replay_episode(
        env, trace.snapshots, width, height, overlays, progress, description=f"video {robot} {label}"
    )
    return caption_episode(frames, label, result.seed, result.outcome)


def side_by_side(*panels: list[np.ndarray]) -> list[np.ndarray]:
    """Recordings next to each other in one frame, left to right; the shorter hold their last frame."""
    length = max(len(frames) for frames in panels)
    gap = np.full((panels[0][0].shape[0], PANEL_GAP, 3), 255, dtype=np.uint8)
    held = [frames + [frames[-1]] * (length - len(frames)) for frames in panels]
    return [np.concatenate([part for frame in row for part in (gap, frame)][1:], axis=1) for row in zip(*held)]
