"""Point-mass mobile robot (paper section VI-A): a double integrator in the x-y plane.

State (x, vx, y, vy); action (ax, ay), the commanded acceleration in m/s^2, in [-5, 5] each.
"""

import numpy as np

import mjcf
from envs.registry import register
from envs.exploration import Exploration
from envs.robot import ActionSet, RobotSpec, StateComponent


def double_integrator(state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """d/dt (x, vx, y, vy) = (vx, ax, vy, ay)."""
    return np.stack([state[..., 1], action[..., 0], state[..., 3], action[..., 1]], axis=-1)


SPEC = register(
    RobotSpec(
        name="point_mass",
        title="PointMass",
        scene=mjcf.ROOT / "point_mass" / "point_mass.xml",
        state=(
            StateComponent("x", "x", "position", 5.0),
            StateComponent("vx", "x", "velocity", 5.0),
            StateComponent("y", "y", "position", 5.0),
            StateComponent("vy", "y", "velocity", 5.0),
        ),
        position=("x", "y"),
        plane=(0, 1),
        actions=ActionSet.box([-5.0, -5.0], [5.0, 5.0]),
        control_timestep=0.1,
        episode_steps=100,
        radius_geom="robot",
        horizon=20,  # 2 s (paper VI-B)
        equations=double_integrator,
        exploration=Exploration("uniform"),  # the paper's random actions (paper VI-B)
    )
)
