"""safediff's benchmark: robots in MJCF, obstacle schedules, dm_control tasks, Gymnasium ids,
headless rendering and videos. It knows nothing about planners and does not import torch.

    import envs
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 0})

A robot of your own: `envs.register(envs.RobotSpec(...))` (see `envs.robot` and docs/robots.md).
A scenario of your own: `envs.register_scenario(envs.Scenario(...))`, or `envs.scenario("module:ATTRIBUTE")`;
fixed layouts: `envs.load_layouts` and `envs.save_layouts` (one JSON layout per line).
Importing `envs` registers the robots of installed `safediff.robots` plugins too, so every robot's
Gymnasium id works in a fresh interpreter: `gymnasium.make("envs:safediff/PointMass-Dynamic-v0")`.
`envs.unflatten_observation(robot, flat)` turns a flat Gymnasium observation back into the task's
observation dictionary.
"""

from envs import _gl  # noqa: F401  (must run before anything imports mujoco)
from envs.imports import lazy_attributes
from envs.perturb import Perturbation
from envs.obstacles import (
    SCENARIOS,
    GapScenario,
    Layout,
    Obstacle,
    ObstacleSchedule,
    Scenario,
    load_layouts,
    save_layouts,
)
from envs.robot import ActionSet, RobotSpec, StateComponent, StateMap
from envs.exploration import Exploration, SaturationWarning
from envs.scene import ObstaclePool
from envs.registry import (
    ROBOTS,
    PluginWarning,
    SpecError,
    all_tasks,
    draw_layout,
    gym_id,
    gym_ids,
    load,
    register,
    register_plugins,
    register_scenario,
    robot_spec,
    scenario,
)
from envs.observations import flatten_observation, unflatten_observation
from envs import point_mass, quadrotor2d  # noqa: E402,F401  (the built-in robots register themselves)

register_plugins()  # last: a plugin's module may `import envs` and find everything above

# dm_control's tasks, imported at their first use: dm_control takes a while to import, and neither the
# registry nor a command's --help needs it.
__getattr__ = lazy_attributes(
    "envs",
    {
        name: "navigation"
        for name in ("DEFAULT_GOAL_RADIUS", "NavigationPhysics", "NavigationTask", "Outcome", "goal_radius_of")
    },
)

__all__ = [
    "DEFAULT_GOAL_RADIUS",
    "ROBOTS",
    "SCENARIOS",
    "ActionSet",
    "Exploration",
    "GapScenario",
    "Layout",
    "NavigationPhysics",
    "NavigationTask",
    "Obstacle",
    "ObstaclePool",
    "ObstacleSchedule",
    "Outcome",
    "Perturbation",
    "PluginWarning",
    "RobotSpec",
    "SaturationWarning",
    "Scenario",
    "SpecError",
    "StateComponent",
    "StateMap",
    "all_tasks",
    "draw_layout",
    "flatten_observation",
    "gym_id",
    "goal_radius_of",
    "gym_ids",
    "load",
    "load_layouts",
    "register",
    "register_plugins",
    "register_scenario",
    "robot_spec",
    "save_layouts",
    "scenario",
    "unflatten_observation",
]
