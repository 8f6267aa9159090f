"""Held-out precision of the transition models (inverse and forward dynamics) in physical units.

The benchmarks print these numbers and the tests bound them; both read a checkpoint through its
own normaliser, so a model is judged in the scaling it was trained in.
"""

from __future__ import annotations

import numpy as np
import torch

import envs
from safediff.models.checkpoint import Checkpoint
from safediff.data.dataset import Dataset


def _normalised(checkpoint: Checkpoint, dataset: Dataset) -> tuple[torch.Tensor, torch.Tensor]:
    scaling = checkpoint.normaliser
    states, actions = (
        torch.as_tensor(scaling.normalise(v.astype(np.float64), which), dtype=torch.float32)
        for v, which in ((dataset.states, "state"), (dataset.actions, "action"))
    )
    return states, actions


def inverse_dynamics_errors(checkpoint: Checkpoint, dataset: Dataset) -> np.ndarray:
    """Absolute errors (transitions, A) of the predicted actions of every held-out transition, in the
    action set's coordinates (`ActionSet`: A a; for the quadrotor total thrust and thrust difference, N)."""
    robot = envs.robot_spec(dataset.robot)
    states, _ = _normalised(checkpoint, dataset)
    first = dataset.windows(2, test=True)
    with torch.no_grad():
        predicted = checkpoint.normaliser.unnormalise(
            checkpoint.network()(states[first], states[first + 1]).double().numpy(), "action"
        )
    return np.abs((predicted - dataset.actions[first]) @ robot.actions.matrix.T)


def forward_dynamics_errors(
    checkpoint: Checkpoint, dataset: Dataset, horizon: int, every: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Mean absolute one-step error per state entry, and end-position errors (m) of open-loop
    rollouts of the dataset's actions over held-out windows of `horizon` states."""
    robot, scaling, network = envs.robot_spec(dataset.robot), checkpoint.normaliser, checkpoint.network()
    states, actions = _normalised(checkpoint, dataset)
    first = dataset.windows(2, test=True)
    with torch.no_grad():
        predicted = scaling.unnormalise(network(states[first], actions[first]).double().numpy(), "state")
        one_step = np.abs(predicted - dataset.states[first + 1]).mean(axis=0)
        starts = dataset.windows(horizon, test=True)[::every]
        state = states[starts]
        for t in range(horizon - 1):  # sequential by nature
            state = network(state, actions[starts + t])
    position = list(robot.position_indices)
    end = scaling.unnormalise(state.double().numpy(), "state")[:, position]
    return one_step, np.linalg.norm(end - dataset.states[starts + horizon - 1][:, position], axis=1)


def first_step_gaps(robot: envs.RobotSpec, plans: np.ndarray) -> np.ndarray:
    """For physical state-action plans (N, H, S + A): how far (m) the plan's second position is from
    where its first action takes its first state under the robot's equations. A w/o ID planner
    executes that action, so this is how far the robot leaves its plan after one step."""
    states, actions = plans[:, 0, : robot.state_dim], plans[:, 0, robot.state_dim :]
    position = list(robot.position_indices)
    return np.linalg.norm(robot.integrate(states, actions)[:, position] - plans[:, 1, position], axis=1)
