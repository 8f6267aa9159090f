"""Speed of offline data collection and of training, on this machine.

Collection: kept transitions per second, and the MuJoCo steps it simulates per second per
thread (short trajectories that are thrown away included), next to the raw single-core
`mj_step` rate of the same model. Target: at least half of the raw rate.
Training: samples per second of each model of the `cpu` preset (forward, backward, Adam).

    python benchmarks/data_and_training.py [--trajectories 3000] [--train-steps 30]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import mujoco
import numpy as np
import torch

import envs
from envs import ObstaclePool
from envs.scene import build_model
from safediff.models.checkpoint import build_network
from safediff.config import preset
from safediff.data.dataset import collect
from safediff.models.schedule import NoiseSchedule
from safediff.training.trainer import Batches


def raw_mj_step_rate(robot: envs.RobotSpec, steps: int = 100_000) -> float:
    model = build_model(robot, ObstaclePool(0, 0))
    data = mujoco.MjData(model)
    data.ctrl[:] = robot.actions.centre
    start = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return steps / (time.perf_counter() - start)


def training_rate(kind: str, trajectory: str | None, robot: envs.RobotSpec, dataset, steps: int) -> float:
    cpu = preset("cpu")
    settings = cpu.training[kind]
    horizon = cpu.horizon(robot)
    batches = Batches(kind, robot, dataset, horizon, trajectory, NoiseSchedule(cpu.diffusion), torch.device("cpu"))
    network = build_network(kind, robot, horizon, trajectory, cpu.to_dict())
    optimiser = torch.optim.Adam(network.parameters(), lr=settings.learning_rate)
    random = np.random.default_rng(0)
    for warm in range(steps + 5):
        if warm == 5:
            start = time.perf_counter()
        optimiser.zero_grad()
        batches.loss(network, batches.draw(random, settings.batch)).backward()
        optimiser.step()
    return steps * settings.batch / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trajectories", type=int, default=3000)
    parser.add_argument("--train-steps", type=int, default=30)
    args = parser.parse_args()
    cpu = preset("cpu")
    print(f"torch threads: {torch.get_num_threads()}, rollout threads: {cpu.data.threads}")
    for robot in envs.ROBOTS.values():
        config = replace(cpu.data, trajectories=args.trajectories)
        start = time.perf_counter()
        dataset = collect(robot, config, cpu.horizon(robot), seed=0, progress=False)
        seconds = time.perf_counter() - start
        substeps = dataset.metadata["simulated_control_steps"] * dataset.metadata["substeps"]
        per_thread = substeps / seconds / config.threads
        raw = raw_mj_step_rate(robot)
        print(
            f"\n{robot.name}: collected {dataset.trajectories} trajectories ({len(dataset.states)} kept transitions) "
            f"in {seconds:.1f} s"
        )
        print(
            f"  kept transitions/s: {len(dataset.states) / seconds:,.0f}; kept share of simulated steps: "
            f"{len(dataset.states) / dataset.metadata['simulated_control_steps']:.1%}"
        )
        print(
            f"  mj_step/s per thread: {per_thread:,.0f}; raw single-core mj_step/s: {raw:,.0f}; ratio "
            f"{per_thread / raw:.2f} (target >= 0.5)"
        )
        print(f"  projected time for 10^5 trajectories: {seconds * 1e5 / dataset.trajectories / 60:.1f} min")
        for kind, trajectory in (
            ("diffusion", "states"),
            ("diffusion", "states-actions"),
            ("value", None),
            ("inverse-dynamics", None),
        ):
            rate = training_rate(kind, trajectory, robot, dataset, args.train_steps)
            steps = cpu.training[kind].steps
            minutes = steps * cpu.training[kind].batch / rate / 60
            print(
                f"  train {kind:<16} {trajectory or '':<15} {rate:>9,.0f} samples/s  ({steps} steps of the cpu preset: "
                f"{minutes:.1f} min)"
            )


if __name__ == "__main__":
    main()
