"""The registry of robots and their tasks, and `load`, as in `dm_control.suite`."""

from __future__ import annotations

from dm_control.rl import control

from envs import point_mass, quadrotor2d
from envs.robot import RobotSpec

_DOMAINS = {module.SPEC.name: module for module in (point_mass, quadrotor2d)}

ROBOTS: dict[str, RobotSpec] = {name: module.SPEC for name, module in _DOMAINS.items()}
ALL_TASKS: tuple[tuple[str, str], ...] = tuple((robot, task) for robot, module in _DOMAINS.items() for task in module.SUITE)


def robot_spec(robot: str) -> RobotSpec:
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; valid robots: {sorted(ROBOTS)}")
    return ROBOTS[robot]


def load(robot: str, scenario: str, task_kwargs: dict | None = None, environment_kwargs: dict | None = None) -> control.Environment:
    """A dm_control environment for `robot` in `scenario`; the seed goes in as `task_kwargs={'random': seed}`.

    Other task options: `goal_radius`, `initial_state` ('rest' or 'random'), `max_steps`,
    `layout` (a `Layout` or a JSON file), `robot_radius` (point mass), `pool`.
    """
    suite = _DOMAINS[robot_spec(robot).name].SUITE
    if scenario not in suite:
        raise ValueError(f"unknown scenario {scenario!r} for robot {robot!r}; valid scenarios: {sorted(suite)}")
    return suite[scenario](environment_kwargs=environment_kwargs, **(task_kwargs or {}))
