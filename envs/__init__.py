"""safediff's benchmark: robots in MJCF, obstacle schedules, dm_control tasks, Gymnasium ids,
headless rendering and videos. It knows nothing about planners and does not import torch.

    import envs
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 0})

A robot of your own: `envs.register(envs.RobotSpec(...))` (see `envs.robot` and docs/robots.md).
Importing `envs` registers the robots of installed `safediff.robots` plugins too, so every robot's
Gymnasium id works in a fresh interpreter: `gymnasium.make("envs:safediff/PointMass-Dynamic-v0")`.
`envs.unflatten_observation(robot, flat)` turns a flat Gymnasium observation back into the task's
observation dictionary.
"""

from envs import _gl  # noqa: F401  (must run before anything imports mujoco)
from envs.navigation import DEFAULT_GOAL_RADIUS, NavigationPhysics, NavigationTask, Outcome
from envs.obstacles import SCENARIOS, Layout, Obstacle, ObstacleSchedule, Scenario
from envs.robot import ActionSet, RobotSpec, StateComponent, StateMap
from envs.scene import ObstaclePool
from envs.registry import (
    ROBOTS,
    PluginWarning,
    SpecError,
    all_tasks,
    gym_id,
    gym_ids,
    load,
    register,
    register_plugins,
    robot_spec,
)
from envs.observations import flatten_observation, unflatten_observation
from envs import point_mass, quadrotor2d  # noqa: E402,F401  (the built-in robots register themselves)

register_plugins()  # last: a plugin's module may `import envs` and find everything above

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
    "PluginWarning",
    "RobotSpec",
    "Scenario",
    "SpecError",
    "StateComponent",
    "StateMap",
    "all_tasks",
    "flatten_observation",
    "gym_id",
    "gym_ids",
    "load",
    "register",
    "register_plugins",
    "robot_spec",
    "unflatten_observation",
]
