"""The normaliser: states and actions to [-1, 1] and back, actions scaled in the action set's own
coordinates (for the quadrotor: total thrust and thrust difference)."""

import numpy as np
import torch

import envs
from safediff.models.normaliser import Normaliser


def test_normaliser_round_trip_and_bounds(robot_name):
    robot = envs.ROBOTS[robot_name]
    normaliser = Normaliser.for_robot(robot)
    low, high = robot.state_bounds
    np.testing.assert_allclose(
        normaliser.normalise(np.stack([low, high]), "state"), [[-1] * robot.state_dim, [1] * robot.state_dim]
    )
    actions = robot.actions.sample(np.random.RandomState(0), 50)
    scaled = normaliser.normalise(actions, "action")
    assert np.all(np.abs(scaled) <= 1 + 1e-12)
    np.testing.assert_allclose(normaliser.unnormalise(scaled, "action"), actions)
    tensor = torch.as_tensor(actions, dtype=torch.float32)
    np.testing.assert_allclose(
        normaliser.unnormalise(normaliser.normalise(tensor, "action"), "action").numpy(), actions, rtol=1e-6
    )
    state = robot.random_state(np.random.RandomState(1))
    sin_cos = [i for i, c in enumerate(robot.state) if c.quantity in ("sin", "cos")]
    np.testing.assert_allclose(normaliser.normalise(state, "state")[sin_cos], state[sin_cos])


def test_actions_are_scaled_in_the_action_sets_coordinates(robot_name):
    """The corners of the action set map to the corners of [-1, 1]^A, so a network's whole output
    range is feasible and each of its coordinates spans one constraint of the set (for the
    quadrotor: total thrust and thrust difference, not rotor thrusts); the scaling survives a
    checkpoint's round trip, and a scaling written before it (no matrix) is a box."""
    robot = envs.ROBOTS[robot_name]
    normaliser = Normaliser.for_robot(robot)
    corners = np.stack(np.meshgrid(*zip(robot.actions.low, robot.actions.high), indexing="ij"), axis=-1).reshape(
        -1, robot.action_dim
    )
    physical = corners @ np.linalg.inv(robot.actions.matrix).T
    np.testing.assert_allclose(np.abs(normaliser.normalise(physical, "action")), 1, atol=1e-12)
    inside = normaliser.unnormalise(np.random.RandomState(2).uniform(-1, 1, (100, robot.action_dim)), "action")
    assert robot.actions.contains(inside).all()
    restored = Normaliser.from_dict(normaliser.to_dict())
    assert restored.matches(normaliser)
    legacy = {k: v for k, v in normaliser.to_dict().items() if k != "action_matrix"}
    np.testing.assert_array_equal(Normaliser.from_dict(legacy).action_matrix, np.eye(robot.action_dim))


def test_quadrotor_actions_span_total_thrust_and_difference():
    robot = envs.ROBOTS["quadrotor2d"]
    normaliser = Normaliser.for_robot(robot)
    hover = robot.actions.centre
    tilt = hover + np.array([1.0, -1.0]) * robot.actions.high[1] / 2  # the largest thrust difference, total unchanged
    np.testing.assert_allclose(normaliser.normalise(np.stack([hover, tilt]), "action"), [[0, 0], [0, 1]], atol=1e-12)
