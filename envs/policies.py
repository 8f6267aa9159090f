"""Model-free policies for looking at the benchmark before any planner exists."""

from __future__ import annotations

import numpy as np

from envs.robot import RobotSpec


class RandomPolicy:
    """Actions uniform over the robot's action set."""

    def __init__(self, robot: RobotSpec, seed: int | None = None):
        self.robot = robot
        self.random = np.random.RandomState(seed)

    def __call__(self, observation) -> np.ndarray:
        return self.robot.actions.sample(self.random)


class ZeroPolicy:
    """The centre of the action set: no acceleration for the point mass, hover thrust for the quadrotor."""

    def __init__(self, robot: RobotSpec, seed: int | None = None):
        self.action = robot.actions.centre

    def __call__(self, observation) -> np.ndarray:
        return self.action.copy()


POLICIES = {"random": RandomPolicy, "zero": ZeroPolicy}


def make_policy(name: str, robot: RobotSpec, seed: int | None = None):
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; valid policies: {sorted(POLICIES)}")
    return POLICIES[name](robot, seed)
