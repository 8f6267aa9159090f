"""Peers' conformance checks: dm_env's EnvironmentTestMixin on every task, Gymnasium's check_env on every id."""

import unittest

import gymnasium
import numpy as np
import pytest
from dm_env import test_utils
from gymnasium.utils.env_checker import check_env

import envs
from envs.policies import RandomPolicy


def _conformance_case(robot: str, scenario: str) -> type:
    class Case(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self):
            return envs.load(robot, scenario, task_kwargs={"random": 0})

        def make_action_sequence(self):
            # Long enough for random actions to end episodes (out of bounds or timeout).
            policy = RandomPolicy(envs.ROBOTS[robot], seed=0)
            for _ in range(envs.ROBOTS[robot].episode_steps + 5):
                yield policy(None)

    Case.__name__ = Case.__qualname__ = f"TestDmEnv_{robot}_{scenario}"
    return Case


for _robot, _scenario in envs.all_tasks():
    _case = _conformance_case(_robot, _scenario)
    globals()[_case.__name__] = _case


@pytest.mark.parametrize("gym_id", envs.gym_ids())
def test_gymnasium_check_env(gym_id):
    _check_gym_env(gym_id)


def _check_gym_env(gym_id: str) -> None:
    env = gymnasium.make(gym_id, render_mode="rgb_array", width=160, height=120)
    try:
        check_env(env.unwrapped)
        env.reset(seed=0)
        assert env.render().shape == (120, 160, 3)
    finally:
        env.close()


def check_conformance(robot: str) -> None:
    """Both conformance suites on every scenario of a robot registered after collection (a test's own robot)."""
    for scenario in envs.SCENARIOS:
        result = unittest.TestResult()
        unittest.defaultTestLoader.loadTestsFromTestCase(_conformance_case(robot, scenario)).run(result)
        assert result.wasSuccessful(), [problem for _, problem in result.failures + result.errors]
        assert result.testsRun > 0
        _check_gym_env(envs.gym_id(envs.ROBOTS[robot], scenario))


def test_every_robot_and_scenario_has_a_task_and_an_id():
    assert set(envs.all_tasks()) == {(r, s) for r in envs.ROBOTS for s in envs.SCENARIOS}
    assert {"point_mass", "quadrotor2d", "unicycle"} <= set(envs.ROBOTS)
    assert {"empty", "static", "dynamic", "crowded", "gaps"} <= set(envs.SCENARIOS)  # and any a test registered
    assert set(envs.gym_ids()) == {
        f"safediff/{robot.title}-{scenario.capitalize()}-v0"
        for robot in envs.ROBOTS.values()
        for scenario in envs.SCENARIOS
    }
    assert "safediff/Unicycle-Dynamic-v0" in gymnasium.registry


def test_gym_episode_reports_outcome_and_obstacles():
    env = gymnasium.make("safediff/PointMass-Dynamic-v0")
    observation, info = env.reset(seed=3)
    assert info["outcome"] is None
    assert info["obstacles"]["obstacle_mask"].sum() == 14
    assert observation.shape == env.observation_space.shape
    terminated = truncated = False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(np.array([5.0, 5.0]))
    assert info["outcome"] in {"collision", "out_of_bounds", "success"}
    env.close()
