"""Precision of the inverse dynamics models on held-out transitions, in physical units.

The error is measured in the action set's own coordinates (`ActionSet`: A a; for the quadrotor
total thrust and thrust difference, in N), per coordinate and as a share of its feasible range,
over every held-out transition of the dataset (`safediff collect` keeps trajectories of at least
the planning horizon, where the plans the model reads come from).

    python benchmarks/inverse_dynamics.py --data data/point_mass-cpu.npz data/quadrotor2d-cpu.npz [--checkpoints FOLDER]
"""

from __future__ import annotations

import argparse
from pathlib import Path


import envs
from safediff.checkpoint import Checkpoint
from safediff.data import Dataset
from safediff.model_errors import inverse_dynamics_errors
from safediff.paths import checkpoint_root


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="datasets (`safediff collect`), one per robot")
    parser.add_argument("--checkpoints", type=Path, help="folder with one checkpoint folder per robot (default: the shipped models)")
    args = parser.parse_args()
    for path in args.data:
        dataset = Dataset.load(path)
        robot = envs.robot_spec(dataset.robot)
        folder = checkpoint_root(args.checkpoints) / dataset.robot
        checkpoint = Checkpoint.load(folder / "inverse-dynamics.pt", kind="inverse-dynamics", robot=dataset.robot)
        errors = inverse_dynamics_errors(checkpoint, dataset)
        error = errors.mean(axis=0)
        span = robot.actions.high - robot.actions.low
        print(f"{dataset.robot} ({len(errors)} held-out transitions, step {checkpoint.step}): mean |error| per action-set coordinate "
              + ", ".join(f"{e:.5f} ({100 * e / s:.2f} % of its range)" for e, s in zip(error, span)))


if __name__ == "__main__":
    main()
