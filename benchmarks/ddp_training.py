"""Training samples per second with 1 and 2 processes (torchrun, gloo on this CPU), and the
time per 1 000 steps of each preset's diffusion model.

Each run is `safediff train diffusion` for `--steps` steps on a dataset collected first; the
time is the training loop's own (`seconds` in the resume file, without start-up), the
samples those of all processes (steps x batch per process x processes). Every process gets
`--threads` torch threads, so 2 processes of 1 thread use the 2 cores as 1 process of 2 does.

    python benchmarks/ddp_training.py [--preset cpu] [--steps 100] [--robot point_mass]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from safediff.config import preset


def run(data: Path, out: Path, preset_name: str, robot: str, steps: int, processes: int, threads: int) -> float:
    launcher = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}"]
    command = [*launcher, "-m", "safediff", "train", "diffusion", "--robot", robot, "--preset", preset_name]
    environment = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    subprocess.run(
        [*command, "--data", str(data), "--out", str(out), "--steps", str(steps)],
        check=True,
        capture_output=True,
        env=environment,
    )
    return torch.load(out / "diffusion-states.resume.pt", weights_only=False)["seconds"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--robot", default="point_mass")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--trajectories", type=int, default=2000)
    args = parser.parse_args()
    settings = preset(args.preset).training["diffusion"]
    batch = settings.batch * settings.grad_accumulation
    with tempfile.TemporaryDirectory() as folder:
        data = Path(folder) / "data.npz"
        subprocess.run(
            [sys.executable, "-m", "safediff", "collect", "--robot", args.robot, "--preset", args.preset]
            + ["--trajectories", str(args.trajectories), "--out", str(data)],
            check=True,
            capture_output=True,
        )
        print(f"{args.preset} preset, {args.robot} diffusion, batch {batch} per process, {args.steps} steps")
        for processes, threads in ((1, 2), (1, 1), (2, 1)):
            seconds = run(
                data, Path(folder) / f"{processes}x{threads}", args.preset, args.robot, args.steps, processes, threads
            )
            samples = args.steps * batch * processes / seconds
            print(
                f"{processes} process(es) x {threads} thread(s): {samples:8.0f} samples/s, "
                f"{seconds / args.steps * 1000:7.1f} s per 1 000 steps (batch {batch * processes})"
            )


if __name__ == "__main__":
    main()
