"""Planar quadrotor (paper eq. 22) in the x-z plane.

State (x, vx, z, vz, sin theta, cos theta, theta_dot); action (T1, T2), the rotor thrusts
in N. The feasible thrusts are total thrust in [0.75, 1.25] m g and |T1 - T2| <= 0.01 m g
(docs/protocol.md); the environment projects every commanded action onto that set.
"""

import numpy as np

import mjcf
from envs.registry import register
from envs.exploration import Exploration
from envs.robot import ActionSet, RobotSpec, StateComponent

MASS = 0.1  # kg
GRAVITY = 9.81  # m/s^2
ARM = 0.1  # d, m
INERTIA = MASS * ARM**2 / 12  # I_yy, kg m^2
HOVER_THRUST = MASS * GRAVITY  # total, N


def equation_22(state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """d/dt (x, vx, z, vz, sin, cos, theta_dot): thrust along the body axis, torque from the difference."""
    sin, cos, spin = state[..., 4], state[..., 5], state[..., 6]
    thrust, difference = action[..., 0] + action[..., 1], action[..., 0] - action[..., 1]
    return np.stack(
        [
            state[..., 1],
            -thrust * sin / MASS,
            state[..., 3],
            thrust * cos / MASS - GRAVITY,
            cos * spin,
            -sin * spin,
            difference * ARM / INERTIA,
        ],
        axis=-1,
    )


SPEC = register(
    RobotSpec(
        name="quadrotor2d",
        title="Quadrotor2D",
        scene=mjcf.ROOT / "quadrotor2d" / "quadrotor2d.xml",
        state=(
            StateComponent("x", "x", "position", 5.0),
            StateComponent("vx", "x", "velocity", 5.0),
            StateComponent("z", "z", "position", 5.0),
            StateComponent("vz", "z", "velocity", 5.0),
            StateComponent("sin_theta", "pitch", "sin", 1.0),
            StateComponent("cos_theta", "pitch", "cos", 1.0),
            StateComponent("theta_dot", "pitch", "velocity", 5.0),
        ),
        position=("x", "z"),
        plane=(0, 2),
        actions=ActionSet(
            matrix=[[1.0, 1.0], [1.0, -1.0]],
            low=[0.75 * HOVER_THRUST, -0.01 * HOVER_THRUST],
            high=[1.25 * HOVER_THRUST, 0.01 * HOVER_THRUST],
        ),
        control_timestep=0.05,
        episode_steps=200,
        radius=ARM,  # the paper's d; the MJCF's box reaches 0.5 mm further, at its corners
        horizon=40,  # 2 s (paper VI-B)
        equations=equation_22,
        exploration=Exploration("uniform"),  # the paper's random actions (paper VI-B)
    )
)
