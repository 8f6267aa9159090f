"""Helpers shared by the tests: per-robot actions that push the robot in a known direction."""

import numpy as np

# An action that drives each robot along a known direction of its plane, from rest:
# the point mass accelerates along +x; the quadrotor, upright, sinks at minimum thrust.
PUSH = {
    "point_mass": (np.array([5.0, 0.0]), np.array([1.0, 0.0])),
    "quadrotor2d": (np.array([0.0, 0.0]), np.array([0.0, -1.0])),
}


def run_until_done(env, action, limit: int = 1000):
    time_step = env.reset()
    for _ in range(limit):
        time_step = env.step(action)
        if time_step.last():
            return time_step
    raise AssertionError("episode did not end")
