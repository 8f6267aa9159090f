"""Closed-loop evaluation (paper section VI-C): many episodes stepped together, planned in one batch.

Episode e uses seed `seed + e` for its layout and for its planner's noise, so an episode's
result does not depend on which others run beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

import envs
from safediff.planner import Models, Planner, PlannerConfig


@dataclass
class EpisodeResult:
    seed: int
    outcome: str
    steps: int
    min_clearance: float  # m, smallest distance of the robot's body to an obstacle at control steps
    plan_seconds: list[float]  # time of each control step's planning (shared by the batch)


def run_episodes(models: Models, scenario: str, config: PlannerConfig, episodes: int, seed: int = 0, goal_radius: float = envs.DEFAULT_GOAL_RADIUS, progress: bool = True) -> list[EpisodeResult]:
    robot = models.robot
    seeds = [seed + e for e in range(episodes)]
    environments = [envs.load(robot.name, scenario, task_kwargs={"random": s, "goal_radius": goal_radius}) for s in seeds]
    planner = Planner(models, config, seeds)
    observations = [env.reset().observation for env in environments]
    clearance = np.full(episodes, np.inf)
    timings: list[list[float]] = [[] for _ in seeds]
    results: dict[int, EpisodeResult] = {}
    active = list(range(episodes))
    with tqdm(total=episodes, desc=f"evaluate {robot.name} {scenario}", unit="episode", disable=not progress) as bar:
        while active:
            actions = planner.act([observations[e] for e in active], active)
            seconds = sum(planner.last.timings.values())
            for i, e in enumerate(active):
                env = environments[e]
                time_step = env.step(actions[i])
                observations[e] = time_step.observation
                timings[e].append(seconds)
                physics = env.physics
                if len(physics.schedule):
                    distance = physics.schedule.signed_distance(physics.robot_position(), physics.data.time).min() - robot.radius
                    clearance[e] = min(clearance[e], distance)
                if time_step.last():
                    results[e] = EpisodeResult(seeds[e], env.task.outcome.value, env.task.steps, float(clearance[e]), timings[e])
                    bar.update()
            active = [e for e in active if e not in results]
    return [results[e] for e in range(episodes)]


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def summarise(results: list[EpisodeResult], limit: int) -> dict:
    outcomes = [r.outcome for r in results]
    steps = [r.steps if r.outcome == "success" else limit for r in results]
    plan = np.concatenate([r.plan_seconds for r in results]) * 1e3
    return {
        "episodes": len(results),
        "success_rate": outcomes.count("success") / len(results),
        "mean_timesteps": float(np.mean(steps)),
        "collisions": outcomes.count("collision"),
        "out_of_bounds": outcomes.count("out_of_bounds"),
        "timeouts": outcomes.count("timeout"),
        "min_clearance": _finite_or_none(min(r.min_clearance for r in results)),  # None without obstacles
        "batch_plan_ms": {"median": float(np.median(plan)), "p95": float(np.percentile(plan, 95))},
        "per_episode": [{k: v for k, v in asdict(r).items() if k != "plan_seconds"} for r in results],
    }
