"""safediff's benchmark: robots in MJCF, obstacle schedules, dm_control tasks, Gymnasium ids,
headless rendering and videos. It knows nothing about planners and does not import torch.

    import envs
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 0})
"""

from envs import _gl  # noqa: F401  (must run before anything imports mujoco)
from envs.navigation import DEFAULT_GOAL_RADIUS, NavigationPhysics, NavigationTask, Outcome
from envs.obstacles import SCENARIOS, Layout, Obstacle, ObstacleSchedule, Scenario
from envs.robot import ActionSet, RobotSpec, StateComponent, StateMap
from envs.scene import ObstaclePool
from envs.suite import ALL_TASKS, ROBOTS, load, robot_spec
from envs import gym_env  # noqa: E402,F401  (registers the Gymnasium ids)

__all__ = [
    "ALL_TASKS",
    "DEFAULT_GOAL_RADIUS",
    "ROBOTS",
    "SCENARIOS",
    "ActionSet",
    "Layout",
    "NavigationPhysics",
    "NavigationTask",
    "Obstacle",
    "ObstaclePool",
    "ObstacleSchedule",
    "Outcome",
    "RobotSpec",
    "Scenario",
    "StateComponent",
    "StateMap",
    "load",
    "robot_spec",
]
