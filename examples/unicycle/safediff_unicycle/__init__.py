"""A differential-drive (unicycle) ground robot for safediff, registered from outside the package.

State (x, vx, y, vy, sin yaw, cos yaw, yaw rate); action (F, tau): the force along the heading
in N and the yaw torque in N m. `pip install -e examples/unicycle` makes it `--robot unicycle`
through the `safediff.robots` entry point; without installing, `--robot safediff_unicycle:SPEC`
from this folder does the same.
"""

from pathlib import Path

import numpy as np

import envs

MASS = 1.0  # kg
INERTIA = 0.01  # yaw, kg m^2
DRAG = 2.0  # N s/m, on each slide
SPIN_DRAG = 0.05  # N m s, on the yaw hinge


def equations(state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """d/dt (x, vx, y, vy, sin, cos, yaw rate): the force along the heading against linear drag."""
    vx, vy, sin, cos, spin = state[..., 1], state[..., 3], state[..., 4], state[..., 5], state[..., 6]
    force, torque = action[..., 0], action[..., 1]
    return np.stack(
        [
            vx,
            (force * cos - DRAG * vx) / MASS,
            vy,
            (force * sin - DRAG * vy) / MASS,
            cos * spin,
            -sin * spin,
            (torque - SPIN_DRAG * spin) / INERTIA,
        ],
        axis=-1,
    )


SPEC = envs.register(
    envs.RobotSpec(
        name="unicycle",
        title="Unicycle",
        scene="unicycle.xml",
        base=Path(__file__).parent,  # the folder the robot file is relative to: this file's
        state=(
            envs.StateComponent("x", "x", "position", 5.0),
            envs.StateComponent("vx", "x", "velocity", 5.0),
            envs.StateComponent("y", "y", "position", 5.0),
            envs.StateComponent("vy", "y", "velocity", 5.0),
            envs.StateComponent("sin_yaw", "yaw", "sin", 1.0),
            envs.StateComponent("cos_yaw", "yaw", "cos", 1.0),
            envs.StateComponent("yaw_rate", "yaw", "velocity", 5.0),
        ),
        position=("x", "y"),
        plane=(0, 1),
        actions=envs.ActionSet.box([-5.0, -0.15], [5.0, 0.15]),
        control_timestep=0.1,
        episode_steps=150,
        horizon=20,  # 2 s, as the paper's robots
        equations=equations,
        exploration=envs.Exploration("uniform"),  # uniform random actions, as the paper's robots
    )
)
