"""The Gymnasium environment (`envs.gym_env`): a seed reproduces its episode, a finished episode stays finished,
and none steps before reset."""

import gymnasium
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import envs


def test_gymnasium_refuses_to_step_a_finished_episode_and_never_starts_a_new_one():
    env = gymnasium.make("safediff/PointMass-Empty-v0", max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and not terminated and info["outcome"] == "timeout"
    position = env.unwrapped.dm_env.physics.robot_position()
    with pytest.raises(ResetNeeded, match=r"ended \(timeout\).*reset"):
        env.step(np.zeros(2))
    np.testing.assert_array_equal(env.unwrapped.dm_env.physics.robot_position(), position)
    observation, _ = env.reset(seed=0)
    assert env.step(np.zeros(2))[0].shape == observation.shape


def test_gymnasium_refuses_to_step_before_reset():
    env = envs.gym_env.NavigationEnv("point_mass", "empty")
    with pytest.raises(ResetNeeded, match="no episode has started"):
        env.step(np.zeros(2))


def test_gymnasium_reset_seed_reproduces():
    env = gymnasium.make("safediff/Quadrotor2D-Dynamic-v0")
    a, _ = env.reset(seed=4)
    env.reset(seed=5)
    b, _ = env.reset(seed=4)
    assert np.array_equal(a, b)
