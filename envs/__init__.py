"""safediff's benchmark: robots in MJCF, obstacle schedules, dm_control tasks, Gymnasium ids,
headless rendering and videos. It knows nothing about planners and does not import torch.

    import envs
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 0})

A robot of your own: `envs.register(envs.RobotSpec(...))` (see `envs.robot` and the README).
"""

from envs import _gl  # noqa: F401  (must run before anything imports mujoco)
from envs.navigation import DEFAULT_GOAL_RADIUS, NavigationPhysics, NavigationTask, Outcome
from envs.obstacles import SCENARIOS, Layout, Obstacle, ObstacleSchedule, Scenario
from envs.robot import ActionSet, RobotSpec, StateComponent, StateMap
from envs.scene import ObstaclePool
from envs.registry import ROBOTS, SpecError, all_tasks, gym_id, gym_ids, load, register, robot_spec
from envs import point_mass, quadrotor2d  # noqa: E402,F401  (the built-in robots register themselves)

__all__ = [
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
    "SpecError",
    "StateComponent",
    "StateMap",
    "all_tasks",
    "gym_id",
    "gym_ids",
    "load",
    "register",
    "robot_spec",
]
