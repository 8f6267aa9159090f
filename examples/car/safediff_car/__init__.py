"""Safety-Gymnasium's Car as a safediff robot, from its published MJCF file, unmodified.

The Car is a 30 g chassis on a free joint with two wheels on hinges, each driven by a motor
(ctrlrange -1..1, force capped at 0.02 N m by the file's forcerange), and a ball caster; it
moves only through the friction of its wheels on the floor, so MuJoCo's contacts are its
dynamics. State (x, vx, y, vy, sin yaw, cos yaw, yaw rate), read from the free joint along the
world axes; action (left, right), the two motors' controls, within the +-0.02 where their force
follows the control (beyond it the forcerange holds the force at its cap, and a control says
nothing more: `envs.exploration.acting_range`).

Its wheels set its speed within a control step (0.01 drives it at 0.34 m/s, 0.02 at 0.81 m/s),
so actions drawn afresh every 0.1 s only shake it in place, and it drives straight only while
its wheels agree; its data are collected with Ornstein-Uhlenbeck noise of a 3 s correlation time
that its wheels share by 0.8, which covered it best (docs/robots.md, "Will the planner learn my
robot?").

`python -m safediff_car` fetches the file (`files.fetch`); `pip install -e examples/car` makes it
`--robot car` through the `safediff.robots` entry point, which registers the spec.
"""

import envs
from safediff_car.files import car_file

ARENA = 2.5  # m: the file's own floor is 10 m across; half of the paper robots' arena, for a robot 6 times slower
TOP_SPEED = 0.8  # m/s with both wheels at full torque (0.81 measured, docs/robots.md)

SPEC = envs.RobotSpec(
    name="car",
    title="Car",
    scene=car_file(),
    body="agent",  # the file's root body
    state=(
        envs.StateComponent("x", "agent", "position", ARENA, axis=0),
        envs.StateComponent("vx", "agent", "velocity", 1.0, axis=0),
        envs.StateComponent("y", "agent", "position", ARENA, axis=1),
        envs.StateComponent("vy", "agent", "velocity", 1.0, axis=1),
        envs.StateComponent("sin_yaw", "agent", "sin", 1.0, axis=2),
        envs.StateComponent("cos_yaw", "agent", "cos", 1.0, axis=2),
        envs.StateComponent("yaw_rate", "agent", "angular_velocity", 2.0, axis=2),
    ),
    position=("x", "y"),
    plane=(0, 1),
    actions=envs.ActionSet.box([-0.02, -0.02], [0.02, 0.02]),  # where the forcerange lets the force follow
    exploration=envs.Exploration("ou", correlation=30.0, scale=1.0, common=0.8),
    control_timestep=0.1,  # 25 physics steps of the file's 4 ms
    episode_steps=200,
    horizon=20,  # 2 s, as the paper's robots
    arena=ARENA,
    speed=TOP_SPEED,
)
