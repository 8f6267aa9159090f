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

import envs
from safediff.checkpoint import Checkpoint
from safediff.data import Dataset
from safediff.model_errors import forward_dynamics_errors
from safediff.paths import checkpoint_root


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
        one_step, drift = forward_dynamics_errors(checkpoint, dataset, horizon)
        names = envs.robot_spec(dataset.robot).state_names
        print(f"{dataset.robot}: one step, mean |error| " + ", ".join(f"{n} {e:.5f}" for n, e in zip(names, one_step)))
        print(f"{dataset.robot}: open loop over {horizon - 1} steps ({len(drift)} held-out windows): end position error median {np.median(drift):.4f} m, p95 {np.percentile(drift, 95):.4f} m")


if __name__ == "__main__":
    main()
