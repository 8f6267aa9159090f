"""Flat Gymnasium observations: back to the task's observation dictionary, and the planners
(diffusion and MPC) acting on them exactly as on the task's dictionaries."""

from dataclasses import replace

import gymnasium
import numpy as np
import pytest

import envs
from envs import Layout, Obstacle, ObstacleSchedule
from safediff.planning import MPCSettings, Planner, PlannerConfig, Policy, make_planner

CONFIG = PlannerConfig(batch=4, warm_start=2, mpc=MPCSettings(samples=32, mpc_iterations=1))


def _task_observation(env: gymnasium.Env) -> dict:
    """The task's observation dictionary now, read from the dm_control task under the Gymnasium env."""
    dm_env = env.unwrapped.dm_env
    return dm_env.task.get_observation(dm_env.physics)


def _assert_same(observation: dict, expected: dict) -> None:
    assert list(observation) == list(expected)
    for key, value in expected.items():
        np.testing.assert_array_equal(observation[key], value, err_msg=key)
        assert observation[key].shape == np.shape(value), key


@pytest.mark.parametrize(("robot", "scenario"), envs.all_tasks())
def test_a_flat_observation_unflattens_to_the_tasks_observation(robot, scenario):
    spec = envs.ROBOTS[robot]
    env = gymnasium.make(envs.gym_id(spec, scenario))
    flat, _ = env.reset(seed=4)
    flats, expected = [flat], [_task_observation(env)]
    action = (spec.actions.low + spec.actions.high) / 2
    for _ in range(3):  # the obstacles have moved
        flats.append(env.step(action)[0])
        expected.append(_task_observation(env))
    for one, task in zip(flats, expected):
        _assert_same(envs.unflatten_observation(robot, one), task)
        np.testing.assert_array_equal(envs.flatten_observation(task), one)
    batch = envs.unflatten_observation(spec, np.stack(flats))
    _assert_same(batch, {key: np.stack([task[key] for task in expected]) for key in expected[0]})


def test_a_layout_with_more_obstacles_than_the_default_slots_unflattens_too():
    circles = [Obstacle.circle((-4.0 + 0.8 * i, 3.0), 0.2) for i in range(10)]  # 10 circles: the pool has 8 slots
    layout = Layout(ObstacleSchedule(circles), start=(0.0, -3.0), goal=(0.0, 0.0))
    env = gymnasium.make("safediff/PointMass-Static-v0", layout=layout)
    flat, _ = env.reset(seed=0)
    observation = envs.unflatten_observation("point_mass", flat)
    assert observation["obstacle_mask"].shape == (18,) and observation["obstacle_mask"].sum() == 10
    _assert_same(observation, _task_observation(env))


@pytest.mark.parametrize("method", ["projection", "feasible", "mppi"])
def test_a_policy_acts_on_a_flat_observation_as_on_the_tasks_observation(smoke_models, method):
    config = replace(CONFIG, method=method)
    on_dicts, on_flat = (Policy(smoke_models["states"], config, seed=5) for _ in range(2))
    env = gymnasium.make("safediff/PointMass-Dynamic-v0")
    flat, _ = env.reset(seed=3)
    for _ in range(3):
        action = on_dicts.act(_task_observation(env))
        np.testing.assert_array_equal(on_flat.act(flat), action)
        flat = env.step(action)[0]


@pytest.mark.parametrize("method", ["projection", "mppi"])
def test_a_planner_acts_on_a_batch_of_flat_observations_as_on_the_tasks_observations(smoke_models, method):
    config, seeds = replace(CONFIG, method=method), [0, 1]
    gym_envs = [gymnasium.make("safediff/PointMass-Dynamic-v0") for _ in seeds]
    flats = np.stack([env.reset(seed=seed)[0] for env, seed in zip(gym_envs, seeds)])
    on_dicts, on_flat = (make_planner(smoke_models["states-actions"], config, seeds) for _ in range(2))
    for _ in range(2):
        actions = on_dicts.act([_task_observation(env) for env in gym_envs])
        np.testing.assert_array_equal(on_flat.act(flats), actions)
        flats = np.stack([env.step(action)[0] for env, action in zip(gym_envs, actions)])


def test_a_flat_observation_of_the_wrong_size_says_what_was_expected(smoke_models):
    flat, _ = gymnasium.make("safediff/PointMass-Dynamic-v0").reset(seed=0)
    policy = Policy(smoke_models["states"], CONFIG, seed=0)
    expected = (
        r"6 entries \(state 4, goal 2\) plus 8 per obstacle slot .*134 with the scene's default 16 slots; got 133"
    )
    with pytest.raises(ValueError, match=expected):
        policy.act(flat[:-1])
    with pytest.raises(ValueError, match="one observation .* got shape \\(1, 1, 134\\)"):
        envs.unflatten_observation("point_mass", flat[None, None])
    with pytest.raises(ValueError, match="3 observations for 2 episodes"):
        Planner(smoke_models["states"], CONFIG, [0, 1]).act(np.stack([flat] * 3))
