"""Precision of the transition models on held-out data, in physical units.

Forward dynamics: the `feasible` method rolls every plan out through it over the whole planning
horizon, so what matters is the drift over H-1 steps, not the one-step error: from the first
state of held-out windows of H steps, the dataset's own actions are rolled out and the end
position compared with the recorded one. Inverse dynamics: the error of the decoded action in
the action set's own coordinates (`ActionSet`: A a; for the quadrotor total thrust and thrust
difference, in N), per coordinate and as a share of its feasible range.

    python benchmarks/transition_models.py --data data/point_mass-cpu.npz data/quadrotor2d-cpu.npz \
        [--checkpoints FOLDER]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import envs
from safediff.models.checkpoint import Checkpoint
from safediff.data.dataset import Dataset
from safediff.models.errors import forward_dynamics_errors, inverse_dynamics_errors
from safediff.paths import checkpoint_root


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--data", type=Path, nargs="+", required=True, help="datasets (`safediff collect`), one per robot"
    )
    parser.add_argument(
        "--checkpoints", type=Path, help="folder with one checkpoint folder per robot (default: the shipped models)"
    )
    args = parser.parse_args()
    for path in args.data:
        dataset = Dataset.load(path)
        robot = envs.robot_spec(dataset.robot)
        folder = checkpoint_root(args.checkpoints) / dataset.robot
        horizon = Checkpoint.load(folder / "diffusion-states.pt").horizon  # the planning horizon
        forward = Checkpoint.load(folder / "dynamics.pt", kind="dynamics", robot=dataset.robot)
        one_step, drift = forward_dynamics_errors(forward, dataset, horizon)
        print(
            f"{dataset.robot} forward dynamics: one step, mean |error| "
            + ", ".join(f"{n} {e:.5f}" for n, e in zip(robot.state_names, one_step))
        )
        print(
            f"{dataset.robot} forward dynamics: open loop over {horizon - 1} steps ({len(drift)} held-out windows): "
            f"end position error median {np.median(drift):.4f} m, p95 {np.percentile(drift, 95):.4f} m"
        )
        inverse = Checkpoint.load(folder / "inverse-dynamics.pt", kind="inverse-dynamics", robot=dataset.robot)
        errors = inverse_dynamics_errors(inverse, dataset)
        span = robot.actions.high - robot.actions.low
        print(
            f"{dataset.robot} inverse dynamics ({len(errors)} held-out transitions, step {inverse.step}): mean |error| "
            "per action-set coordinate "
            + ", ".join(f"{e:.5f} ({100 * e / s:.2f} % of its range)" for e, s in zip(errors.mean(axis=0), span))
        )


if __name__ == "__main__":
    main()
