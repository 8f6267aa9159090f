"""Planners from outside the package, evaluated on the same protocol as the package's own: the
protocol they implement and the adapters that drive them.

A planner of yours implements `EpisodePlanner` (batched: `reset` with the episodes' robot and
seeds, `act` on the running episodes' observations) or is a plain Gymnasium policy, a callable
from the flat observation to the action (`GymnasiumPolicy` wraps it). The registry
(`safediff.planning.methods`) makes it a method, from an entry point or `--method module:ATTRIBUTE`.

The evaluation drives it through `OutsidePlanner`, which times each call, checks what it returns
and records its optional plans (`EpisodePlanner.plans`) for the tracking metric and the videos.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

import envs
from envs.observations import flatten_observation
from safediff.planning.base import PlanRecord, episode_observations


@runtime_checkable
class EpisodePlanner(Protocol):
    """What a planner from outside the package implements (docs/benchmark.md, "Your planner").

    Optionally it sets `plans` in `act`: an array (len(episodes), H, 2) of each running episode's
    planned positions, H >= 2, `plans[:, 0]` where the robot is; the tracking metric reads
    `plans[:, 1]`, and the videos draw them."""

    def reset(self, robot: envs.RobotSpec, seeds: Sequence[int]) -> None:
        """New episodes of `robot`: episode e has seed `seeds[e]`. Called once before the first `act`."""

    def act(self, observations: Sequence[Mapping[str, np.ndarray]], episodes: Sequence[int]) -> np.ndarray:
        """Actions (len(episodes), robot.action_dim) for the running `episodes` (indices into the seeds, in
        order), each observation the task's dictionary (`envs.NavigationTask.get_observation`)."""


class GymnasiumPolicy:
    """Any Gymnasium policy, `policy(flat_observation) -> action`, as an `EpisodePlanner`: each running
    episode's observation flattened as `gymnasium.make(id)` gives it (`envs.flatten_observation`), one
    call per episode, so a model trained elsewhere runs unchanged. A stable-baselines3 model is
    `GymnasiumPolicy(lambda o: model.predict(o, deterministic=True)[0])`."""

    def __init__(self, policy: Callable[[np.ndarray], Any]):
        if not callable(policy):
            raise TypeError(f"a Gymnasium policy is a callable from the flat observation to the action, got {policy!r}")
        self.policy = policy

    def reset(self, robot: envs.RobotSpec, seeds: Sequence[int]) -> None:
        pass

    def act(self, observations: Sequence[Mapping[str, np.ndarray]], episodes: Sequence[int]) -> np.ndarray:
        return np.stack([np.asarray(self.policy(flatten_observation(o)), dtype=np.float64) for o in observations])


class OutsidePlanner:
    """An `EpisodePlanner` driven as the evaluation drives every planner (`safediff.planning.BatchPlanner`)."""

    def __init__(self, planner: EpisodePlanner, robot: envs.RobotSpec, seeds: Sequence[int], name: str):
        self.planner, self.robot, self.name, self.count = planner, robot, name, len(seeds)
        self.last: PlanRecord | None = None
        planner.reset(robot, list(seeds))

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        observations, episodes = episode_observations(self.robot, observations, episodes, self.count)
        started = time.perf_counter()
        actions = self.planner.act(observations, episodes)
        seconds = time.perf_counter() - started
        count, expected = len(episodes), (len(episodes), self.robot.action_dim)
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != expected or not np.all(np.isfinite(actions)):
            problem = f"shape {actions.shape}" if actions.shape != expected else "values that are not finite"
            raise ValueError(
                f"method {self.name!r}: act returned {problem}; it must return finite actions of shape {expected} "
                f"(one row of {self.robot.action_dim} per running episode)"
            )
        nowhere = np.full((count, 1), np.inf)
        self.last = PlanRecord(
            self._plans(observations, count),
            np.zeros((count, 1)),
            np.zeros(count, dtype=int),
            np.zeros((count, 1), dtype=bool),
            np.zeros(count, dtype=bool),
            nowhere,
            nowhere,
            {"act": seconds},
        )
        return actions

    def _plans(self, observations: list[Mapping[str, np.ndarray]], count: int) -> np.ndarray:
        """(E, 1, H, state_dim): the planner's planned positions in the states' position entries (the
        other entries unknown, NaN); without plans, H = 2 steps of NaN (no tracking error)."""
        given = getattr(self.planner, "plans", None)
        if given is None:
            return np.full((count, 1, 2, self.robot.state_dim), np.nan)
        positions = np.asarray(given, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[0] != count or positions.shape[1] < 2 or positions.shape[2] != 2:
            raise ValueError(
                f"method {self.name!r}: its plans have shape {positions.shape}; they must be (running episodes, H, 2) "
                f"= ({count}, H >= 2, 2), planned positions with plans[:, 0] the current one"
            )
        plans = np.full((count, 1, positions.shape[1], self.robot.state_dim), np.nan)
        plans[:, 0][..., list(self.robot.position_indices)] = positions
        return plans

    def reset(self, episodes: list[int] | None = None) -> None:
        """Nothing to forget here: an outside planner starts its episodes in its own `reset`."""
