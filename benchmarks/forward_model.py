"""Precision of the forward dynamics models on held-out data: one step, and open loop over a plan.

The `feasible` method rolls every plan out through the forward model over the whole planning
horizon, so what matters is the drift over H-1 steps, not the one-step error: from the first
state of held-out windows of H steps, the dataset's own actions are rolled out and the end
position compared with the recorded one.

    python benchmarks/forward_model.py --data data/point_mass-cpu.npz data/quadrotor2d-cpu.npz [--checkpoints FOLDER]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import envs
from safediff.checkpoint import Checkpoint
from safediff.data import Dataset
from safediff.normaliser import Normaliser
from safediff.paths import checkpoint_root


def held_out_errors(checkpoint: Checkpoint, dataset: Dataset, horizon: int, every: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Mean absolute one-step error per state entry, and end-position errors (m) of open-loop rollouts of `horizon` states."""
    robot = envs.robot_spec(dataset.robot)
    network, normaliser = checkpoint.network(), Normaliser.for_robot(robot)
    states = torch.as_tensor(normaliser.normalise(dataset.states.astype(np.float64), "state"), dtype=torch.float32)
    actions = torch.as_tensor(normaliser.normalise(dataset.actions.astype(np.float64), "action"), dtype=torch.float32)
    first = dataset.windows(2, test=True)
    with torch.no_grad():
        predicted = normaliser.unnormalise(network(states[first], actions[first]).double().numpy(), "state")
        one_step = np.abs(predicted - dataset.states[first + 1]).mean(axis=0)
        starts = dataset.windows(horizon, test=True)[::every]
        state = states[starts]
        for t in range(horizon - 1):  # sequential by nature
            state = network(state, actions[starts + t])
    position = list(robot.position_indices)
    end = normaliser.unnormalise(state.double().numpy(), "state")[:, position]
    return one_step, np.linalg.norm(end - dataset.states[starts + horizon - 1][:, position], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="datasets (`safediff collect`), one per robot")
    parser.add_argument("--checkpoints", type=Path, help="folder with one checkpoint folder per robot (default: the shipped models)")
    args = parser.parse_args()
    for path in args.data:
        dataset = Dataset.load(path)
        folder = checkpoint_root(args.checkpoints) / dataset.robot
        checkpoint = Checkpoint.load(folder / "dynamics.pt", kind="dynamics", robot=dataset.robot)
        horizon = Checkpoint.load(folder / "diffusion-states.pt").horizon  # the planning horizon
        one_step, drift = held_out_errors(checkpoint, dataset, horizon)
        names = envs.robot_spec(dataset.robot).state_names
        print(f"{dataset.robot}: one step, mean |error| " + ", ".join(f"{n} {e:.5f}" for n, e in zip(names, one_step)))
        print(f"{dataset.robot}: open loop over {horizon - 1} steps ({len(drift)} held-out windows): end position error median {np.median(drift):.4f} m, p95 {np.percentile(drift, 95):.4f} m")


if __name__ == "__main__":
    main()
