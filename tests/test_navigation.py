"""The navigation task (`envs.navigation`): same seed, same episode, bit for bit; bad input gives clear errors."""

import numpy as np
import pytest

import envs
from envs.policies import RandomPolicy


def _rollout(robot: str, seed: int, steps: int = 60):
    env = envs.load(robot, "dynamic", task_kwargs={"random": seed})
    policy = RandomPolicy(envs.ROBOTS[robot], seed=seed)
    observations = [env.reset().observation]
    for _ in range(steps):
        time_step = env.step(policy(None))
        observations.append(time_step.observation)
        if time_step.last():
            break
    return observations, env.task.outcome


def test_same_seed_same_episode_bit_for_bit(robot_name):
    first, outcome_a = _rollout(robot_name, 11)
    second, outcome_b = _rollout(robot_name, 11)
    assert outcome_a == outcome_b and len(first) == len(second)
    for a, b in zip(first, second):
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    other, _ = _rollout(robot_name, 12)
    assert not np.array_equal(first[0]["obstacle_position"], other[0]["obstacle_position"])


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="point_mass"):
        envs.load("humanoid", "empty")
    with pytest.raises(ValueError, match="dynamic"):
        envs.load("point_mass", "maze")


@pytest.mark.parametrize("action", [np.array([np.nan, 0.0]), np.array([0.0, np.inf])])
def test_non_finite_actions_are_refused(action):
    env = envs.load("point_mass", "empty", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step(action)


@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((2, 1)), np.float64(0.0)])
def test_wrongly_shaped_actions_are_refused(action):
    env = envs.load("quadrotor2d", "empty", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(action)


def test_random_start_needs_an_empty_scenario():
    with pytest.raises(ValueError, match="initial_state"):
        envs.load("point_mass", "static", task_kwargs={"initial_state": "random"})


def test_random_start_draws_moving_states(robot_name):
    env = envs.load(robot_name, "empty", task_kwargs={"initial_state": "random", "random": 1})
    state = env.reset().observation["state"]
    spec = envs.ROBOTS[robot_name]
    velocities = [i for i, c in enumerate(spec.state) if c.quantity == "velocity"]
    assert np.all(state[velocities] != 0)
    low, high = spec.state_bounds
    assert np.all((state >= low) & (state <= high))


def test_robot_radius_option():
    env = envs.load("point_mass", "empty", task_kwargs={"robot_radius": 0.2, "random": 0})
    assert env.physics.named.model.geom_size["robot", 0] == 0.2
    with pytest.raises(ValueError, match="robot_radius"):
        envs.load("quadrotor2d", "empty", task_kwargs={"robot_radius": 0.2})
