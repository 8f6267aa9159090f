"""Helpers shared by the tests: actions derived from a robot's spec, running an episode out,
work that must never start, and the smallest reproduce."""

import functools
from typing import TYPE_CHECKING

import numpy as np
import pytest

import envs
from envs import Layout, ObstacleSchedule

if TYPE_CHECKING:
    from safediff.reproduce.config import ReproduceConfig

SHIPPED_ROBOTS = ("point_mass", "quadrotor2d")  # the robots whose models ship inside the package


@functools.cache
def push(robot_name: str) -> tuple[np.ndarray, np.ndarray]:
    """An action that drives the robot from rest along a straight line, and that line's direction.

    Read from the spec alone: one coordinate of the action set at the end of its range, the others
    at their centre (the point mass accelerates along an axis, the quadrotor sinks at minimum
    thrust, the unicycle drives ahead), whichever moves the robot farthest in one second along
    a line (within 1 % of the distance; the quadrotor's thrust difference turns it instead); where
    none does, every coordinate at the same end (the Car's two wheels)."""
    robot = envs.ROBOTS[robot_name]
    actions = robot.actions
    middle = (actions.low + actions.high) / 2
    single = []
    for coordinate in range(robot.action_dim):
        for end in (actions.low, actions.high):
            rotated = middle.copy()
            rotated[coordinate] = end[coordinate]
            single.append(rotated)
    best = _straightest(robot_name, single)
    return best if best[0] is not None else _straightest(robot_name, [actions.low, actions.high])


def _straightest(robot_name: str, corners: list[np.ndarray]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Of the actions at these points of the action set, the one that drives the robot farthest in one
    second along a line, and the line's direction; (None, None) where none keeps to a line."""
    robot = envs.ROBOTS[robot_name]
    best = (0.0, None, None)
    for corner in corners:
        action = np.linalg.solve(robot.actions.matrix, corner)
        goal = (0.98 * robot.arena, 0.98 * robot.arena)
        layout = Layout(ObstacleSchedule([], robot.arena), start=(0.0, 0.0), goal=goal)
        env = envs.load(robot_name, "empty", task_kwargs={"layout": layout})
        env.reset()
        path = np.array(
            [env.step(action) and env.physics.robot_position() for _ in range(round(1.0 / robot.control_timestep))]
        )
        moved = path[-1]
        off_line = np.abs(path @ np.array([-moved[1], moved[0]])) / max(np.linalg.norm(moved), 1e-12)
        if np.linalg.norm(moved) > best[0] and off_line.max() < 0.01 * np.linalg.norm(moved):
            best = (float(np.linalg.norm(moved)), action, moved / np.linalg.norm(moved))
    return best[1], best[2]


def run_until_done(env, action, limit: int = 1000):
    time_step = env.reset()
    for _ in range(limit):
        time_step = env.step(action)
        if time_step.last():
            return time_step
    raise AssertionError("episode did not end")


def _no_work(monkeypatch, module: str, name: str) -> None:
    """Replace `module.name` with a function that fails the test: the work must never start."""
    monkeypatch.setattr(f"{module}.{name}", lambda *a, **k: pytest.fail(f"{name} ran"))


def tiny_reproduction(max_steps: int, **changes) -> "ReproduceConfig":
    """The smallest reproduce: the point mass's w/ ID Table III and Fig. 2 (5 cells), one short episode
    each, no Fig. 1, safety table, further Table III or videos, unless `changes` ask for them."""
    from safediff.reproduce.config import ReproduceConfig

    settings = dict(
        episodes=1,
        sweep_episodes=1,
        robots=("point_mass",),
        trajectories=("states",),
        sweep_robots=(),
        safety_methods=(),
        selections=(),
        videos=False,
        max_steps=max_steps,
    )
    return ReproduceConfig("test", **(settings | changes))
