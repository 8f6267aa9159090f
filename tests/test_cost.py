"""The safe-RL cost convention: a cost of 1 at every step with a contact (Safety-Gymnasium's), its
episode total, and `terminate_on_collision=False`, which lets an episode go on after a contact."""

import gymnasium
import numpy as np
import pytest

import envs
from envs import Obstacle, ObstacleSchedule

# A point mass at rest pushed at a wall 1.15 m ahead of its centre: it reaches the wall in its 7th
# step, bounces, is pushed back against it until step 12, then drives off to the goal behind it.
WALL = envs.Layout(ObstacleSchedule([Obstacle.box((1.5, 0.0), (0.3, 2.0))]), start=(0.0, 0.0), goal=(-4.0, 0.0))
PUSH = [np.array([5.0, 0.0])] * 12 + [np.array([-5.0, 0.0])] * 30
CONTACT_STEPS = 6  # steps 7 to 12


def _episode(**options) -> tuple[list[float], list[float], list[np.ndarray], envs.Outcome]:
    """Costs, the substeps' clearances and the states of the push, until the episode ends."""
    env = envs.load("point_mass", "static", task_kwargs={"layout": WALL, **options})
    env.reset()
    assert env.task.cost == env.task.cost_total == 0.0
    costs, clearances, states = [], [], []
    for action in PUSH:
        time_step = env.step(action)
        costs.append(env.task.cost)
        clearances.append(env.physics.substep_clearance)
        states.append(time_step.observation["state"])
        assert env.task.cost_total == sum(costs)
        if time_step.last():
            break
    return costs, clearances, states, env.task.outcome


def test_the_cost_is_one_exactly_at_the_steps_with_a_contact_and_the_episode_goes_on():
    """With terminate_on_collision=False the robot stays against the wall for several steps, then
    reaches its goal: the cost is 1 at exactly the steps where its body overlapped the wall at a
    substep (a negative clearance, measured from the geometry rather than from MuJoCo's contacts)."""
    costs, clearances, _, outcome = _episode(terminate_on_collision=False)
    touched = [float(c < 0) for c in clearances]
    assert costs == touched
    assert sum(costs) == CONTACT_STEPS and costs.index(1.0) == 6
    assert outcome is envs.Outcome.SUCCESS and len(costs) > 12  # as if no contact had happened


def test_by_default_the_episode_ends_at_the_first_contact_with_its_cost():
    costs, _, states, outcome = _episode()
    assert outcome is envs.Outcome.COLLISION
    assert costs == [0.0] * 6 + [1.0]
    _, _, going_on, _ = _episode(terminate_on_collision=False)
    np.testing.assert_array_equal(states, going_on[: len(states)])  # the same episode up to the contact


def test_the_gymnasium_info_carries_the_cost_and_make_takes_the_option():
    env = gymnasium.make(envs.gym_id(envs.ROBOTS["point_mass"], "static"), layout=WALL, terminate_on_collision=False)
    _, info = env.reset(seed=0)
    assert info["cost"] == 0.0
    costs, ended = [], False
    for action in PUSH:
        _, _, terminated, truncated, info = env.step(action)
        costs.append(info["cost"])
        if terminated or truncated:
            ended = True
            break
    assert ended and info["outcome"] == "success"
    assert costs == _episode(terminate_on_collision=False)[0]


def test_terminate_on_collision_must_be_true_or_false():
    with pytest.raises(TypeError, match="terminate_on_collision must be True or False, got 'no'"):
        envs.load("point_mass", "static", task_kwargs={"terminate_on_collision": "no"})
