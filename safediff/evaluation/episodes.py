"""Closed-loop evaluation (paper section VI-C): many episodes stepped together, planned in one batch.

Episode e uses seed `seed + e` for its layout and for its planner's noise, so an episode's
result does not depend on which others run beside it; with a fixed set of `layouts`, episode e
runs on layout e (its start and goal drawn by seed `seed + e` where the layout has none).

`task_options` are the task's (`envs.NavigationTask`): `terminate_on_collision=False` goes on
after a contact, counting the cost of every contact step (Safety-Gymnasium's convention), and
`perturb` changes the simulated robot behind the planner's back (model mismatch).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch
from tqdm import tqdm

import envs  # first: it chooses MuJoCo's OpenGL backend
from dm_control.rl import control
from safediff.evaluation.records import recorded_settings
from safediff.devices import describe
from safediff.models.checkpoint import Models
from safediff.planning import PlannerConfig, get_method, make_planner
from safediff.planning.methods import with_method_defaults
from safediff.planning.base import bind_environments


@dataclass
class EpisodeTrace:
    """What a video of an episode draws, kept while it runs in a batch: the physics at every
    control step from the reset on, and the plans made there (so the video is that episode)."""

    snapshots: list[np.ndarray]  # `NavigationPhysics.snapshot()` after the reset and after every step
    plans: list[np.ndarray]  # (B, H, 2) positions of the batch planned at each step, float32
    chosen: list[int]  # the executed plan of each batch


@dataclass
class EpisodeResult:
    seed: int
    outcome: str
    steps: int
    min_clearance: float  # m, smallest distance of the robot's body to an obstacle at control steps
    min_clearance_substeps: float  # m, the same over every physics substep
    fallback_steps: int  # control steps at which no plan was safe
    tracking_errors: list[float]  # m per control step, distance of the position reached to the chosen plan's next one
    # (NaN where the planner gave no plan: an outside planner without `plans`)
    plan_seconds: list[float]  # wall time of each control step's planning call (shared by the batch)
    planned_together: list[int]  # episodes in that call
    cost: float = 0.0  # control steps at which the robot touched an obstacle (`task.cost_total`)
    trace: EpisodeTrace | None = None  # with `run_episodes(..., trace=True)`

    def row(self) -> dict:
        """The episode's line of a summary: its numbers, without the per-step lists."""
        return {
            "seed": self.seed,
            "outcome": self.outcome,
            "steps": self.steps,
            "min_clearance": _finite_or_none(self.min_clearance),
            "min_clearance_substeps": _finite_or_none(self.min_clearance_substeps),
            "tracking_error_median": _finite_or_none(_nan_statistic(np.median, [self.tracking_errors])),
            "tracking_error_max": _finite_or_none(_nan_statistic(np.max, [self.tracking_errors])),
            "fallback_steps": self.fallback_steps,
            "cost": self.cost,
        }


def method_config(config: PlannerConfig, method: str) -> PlannerConfig:
    """`config` for `method`; an unknown method is refused with the registered ones."""
    get_method(method)
    return replace(config, method=method)


def episode_environment(
    robot: str,
    scenario: str,
    seed: int,
    goal_radius: float | None = None,
    max_steps: int | None = None,
    layout: envs.Layout | None = None,
    task_options: Mapping | None = None,
) -> control.Environment:
    """The environment of the episode with seed `seed` (on `layout` where given), as evaluation runs it."""
    task = {"random": seed, "goal_radius": goal_radius, "max_steps": max_steps, "layout": layout}
    return envs.load(robot, scenario, task_kwargs={**task, **(task_options or {})})


def run_episodes(
    models: Models,
    scenario: str,
    config: PlannerConfig,
    episodes: int,
    seed: int = 0,
    goal_radius: float | None = None,  # None: the robot's, the paper's scaled with its arena
    max_steps: int | None = None,
    progress: bool = True,
    trace: bool = False,
    description: str | None = None,
    layouts: Sequence[envs.Layout] | None = None,
    task_options: Mapping | None = None,
) -> list[EpisodeResult]:
    """`max_steps` shortens the episode limit (None: the robot's, as the protocol asks); `trace`
    keeps each episode's `EpisodeTrace`, to draw its video afterwards; `layouts` (at least
    `episodes` of them) fix episode e's world to layout e."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if scenario not in envs.SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid scenarios: {sorted(envs.SCENARIOS)}")
    if layouts is not None and len(layouts) < episodes:
        raise ValueError(f"{episodes} episodes need as many layouts, got {len(layouts)}")
    robot = models.robot
    seeds = [seed + e for e in range(episodes)]
    environments = [
        episode_environment(
            robot.name, scenario, s, goal_radius, max_steps, None if layouts is None else layouts[e], task_options
        )
        for e, s in enumerate(seeds)
    ]
    planner = make_planner(models, config, seeds)
    bind_environments(planner, environments)
    observations = [env.reset().observation for env in environments]
    traces = [EpisodeTrace([env.physics.snapshot()], [], []) if trace else None for env in environments]
    clearance, substep_clearance = np.full(episodes, np.inf), np.full(episodes, np.inf)
    tracking: list[list[float]] = [[] for _ in seeds]
    fallbacks = np.zeros(episodes, dtype=int)
    timings: list[list[float]] = [[] for _ in seeds]
    together: list[list[int]] = [[] for _ in seeds]
    results: dict[int, EpisodeResult] = {}
    active = list(range(episodes))
    description = description or f"{robot.name} {scenario} {config.method}"
    with tqdm(total=episodes, desc=description, unit="episode", disable=not progress) as bar:
        while active:
            actions = planner.act([observations[e] for e in active], active)
            last = planner.last
            seconds = sum(last.timings.values())  # the planner's own timing of its stages
            planned_next = last.plans[np.arange(len(active)), last.chosen, 1][:, list(robot.position_indices)]
            for i, e in enumerate(active):
                env = environments[e]
                time_step = env.step(actions[i])
                observations[e] = time_step.observation
                timings[e].append(seconds)
                together[e].append(len(active))
                physics = env.physics
                position = physics.robot_position()
                tracking[e].append(float(np.linalg.norm(position - planned_next[i])))
                fallbacks[e] += int(last.fallback[i])
                if trace:
                    traces[e].snapshots.append(physics.snapshot())
                    traces[e].plans.append(last.plans[i][..., list(robot.position_indices)].astype(np.float32))
                    traces[e].chosen.append(int(last.chosen[i]))
                if len(physics.schedule):
                    distance = physics.schedule.signed_distance(position, physics.data.time).min() - robot.radius
                    clearance[e] = min(clearance[e], distance)
                    substep_clearance[e] = min(substep_clearance[e], physics.substep_clearance)
                if time_step.last():
                    results[e] = EpisodeResult(
                        seeds[e],
                        env.task.outcome.value,
                        env.task.steps,
                        float(clearance[e]),
                        float(substep_clearance[e]),
                        int(fallbacks[e]),
                        tracking[e],
                        timings[e],
                        together[e],
                        float(env.task.cost_total),
                        traces[e],
                    )
                    bar.update()
            active = [e for e in active if e not in results]
    return [results[e] for e in range(episodes)]


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _nan_statistic(statistic: Callable, parts: list[list[float]]) -> float:
    """`statistic` of the finite values of `parts` together; NaN where there is none."""
    values = np.concatenate([np.asarray(part, dtype=np.float64) for part in parts])
    values = values[np.isfinite(values)]
    return float(statistic(values)) if len(values) else float("nan")


def failures(summary: Mapping) -> list[str]:
    """One line per failed episode of a summary (its seed, outcome, last step and fallback steps):
    why a method fails, to be read without rerunning it."""
    return [
        f"seed {row['seed']}: {row['outcome']} at step {row['steps']}, {row['fallback_steps']} fallback steps"
        for row in summary["per_episode"]
        if row["outcome"] != "success"
    ]


def summarise(results: list[EpisodeResult], limit: int) -> dict:
    """The paper's metrics; failures count as the episode limit in the mean timesteps."""
    outcomes = [r.outcome for r in results]
    steps = [r.steps if r.outcome == "success" else limit for r in results]
    calls = np.concatenate([r.plan_seconds for r in results]) * 1e3
    together = np.concatenate([r.planned_together for r in results])
    tracking = [r.tracking_errors for r in results]
    return {
        "episodes": len(results),
        "success_rate": outcomes.count("success") / len(results),
        "mean_timesteps": float(np.mean(steps)),
        "collisions": outcomes.count("collision"),
        "out_of_bounds": outcomes.count("out_of_bounds"),
        "timeouts": outcomes.count("timeout"),
        "min_clearance": _finite_or_none(min(r.min_clearance for r in results)),  # None without obstacles
        "min_clearance_substeps": _finite_or_none(min(r.min_clearance_substeps for r in results)),
        "fallback_steps": int(
            sum(r.fallback_steps for r in results)
        ),  # control steps, all episodes, at which no plan was safe
        "tracking_error_m": {  # None: the planner gave no plans to track
            "median": _finite_or_none(_nan_statistic(np.median, tracking)),
            "max": _finite_or_none(_nan_statistic(np.max, tracking)),
        },
        # Safety-Gymnasium's cost: control steps in contact with an obstacle. Ending at the first
        # contact (the paper's protocol), an episode's cost is 0 or 1.
        "cost": {
            "mean": float(np.mean([r.cost for r in results])),
            "violation_rate": float(np.mean([r.cost > 0 for r in results])),  # episodes with any contact
        },
        # Wall time of a control step's planning call, seen by each episode-step; in a batched
        # evaluation one call plans all active episodes (mean count in `planned_together`).
        "latency_ms": {
            "median": float(np.median(calls)),
            "p95": float(np.percentile(calls, 95)),
            "planned_together": float(together.mean()),
        },
        "per_episode": [r.row() for r in results],
    }


def evaluate(
    models: Models,
    scenario: str,
    config: PlannerConfig,
    episodes: int,
    seed: int = 0,
    max_steps: int | None = None,
    progress: bool = True,
    runner: Callable[..., list[EpisodeResult]] = run_episodes,
    layouts: Sequence[envs.Layout] | None = None,
    terminate_on_collision: bool = True,
    perturb: envs.Perturbation = envs.Perturbation(),
) -> dict:
    """Run `episodes` closed-loop episodes and return the summary with everything that produced it.
    The method is `config.method`; `runner` runs them (`run_episodes`, or
    `safediff.reproduce.cluster.episode_runner` for chunks on Ray). The protocol's options
    (`layouts`, `terminate_on_collision`, `perturb`) are recorded where they differ from the paper's."""
    method = get_method(config.method)  # refused here, before any episode (on Ray, before any task)
    config = with_method_defaults(config, models)  # recorded as it runs
    limit = models.robot.episode_steps if max_steps is None else max_steps
    radius = envs.goal_radius_of(models.robot)
    options = _protocol_options(layouts, terminate_on_collision, perturb)
    results = runner(models, scenario, config, episodes, seed=seed, max_steps=limit, progress=progress, **options)
    return {
        "robot": models.robot.name,
        "scenario": scenario,
        "scenario_rules": envs.SCENARIOS[scenario].for_robot(models.robot).describe(),  # as scaled to the robot
        "method": config.method,
        "kind": models.trajectory,
        "seed": seed,
        "episode_limit": limit,
        # the goal radius where it is not the paper's: a robot whose arena scales it (`envs.goal_radius_of`)
        **({} if radius == envs.DEFAULT_GOAL_RADIUS else {"goal_radius": radius}),
        **summarise(results, limit),
        "settings": recorded_settings(config),
        "torch_threads": torch.get_num_threads(),  # torch's last bits depend on it (safediff.threads)
        # the device where it is a GPU, so that a CPU summary keeps the bytes it had before there was a choice
        **({} if models.device.type == "cpu" else {"device": describe(models.device)}),
        "checkpoint": None if models.diffusion_path is None else str(models.diffusion_path),
        "models": models.fingerprint,
        **({"distilled_model": models.fingerprint_of("distilled")} if config.denoising.sampler == "distilled" else {}),
        **({} if method.source is None else {"method_source": method.source}),
        **protocol_record(layouts, terminate_on_collision, perturb),
    }


def task_options(terminate_on_collision: bool = True, perturb: envs.Perturbation = envs.Perturbation()) -> dict:
    """The task's options for the protocol's, none where they are the paper's."""
    return {
        **({} if terminate_on_collision else {"terminate_on_collision": False}),
        **({} if perturb.nominal else {"perturb": perturb}),
    }


def _protocol_options(
    layouts: Sequence[envs.Layout] | None, terminate_on_collision: bool, perturb: envs.Perturbation
) -> dict:
    """`run_episodes`' options for the protocol's, none where they are the paper's (so that a runner
    written before them, such as a Ray chunk's, is called as it was)."""
    options = task_options(terminate_on_collision, perturb)
    return {**({} if layouts is None else {"layouts": list(layouts)}), **({"task_options": options} if options else {})}


def layouts_digest(layouts: Sequence[envs.Layout]) -> str:
    """Identifies a set of layouts by what they hold (not by their file's formatting)."""
    lines = "".join(json.dumps(layout.to_dict(), sort_keys=True) + "\n" for layout in layouts)
    return hashlib.sha256(lines.encode()).hexdigest()[:16]


def protocol_record(
    layouts: Sequence[envs.Layout] | None, terminate_on_collision: bool, perturb: envs.Perturbation
) -> dict:
    """The protocol's options where they differ from the paper's, as results record them: the layouts
    by their count and a hash of their JSON lines, the perturbation by its non-nominal entries."""
    record: dict = {}
    if layouts is not None:
        record["layouts"] = {"count": len(layouts), "sha256": layouts_digest(layouts)}
    if not terminate_on_collision:
        record["terminate_on_collision"] = False
    if not perturb.nominal:
        record["perturb"] = perturb.describe()
    return record
