"""torchrun: several gloo processes train one model, write one checkpoint and resume with any count."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import envs
from safediff.models.checkpoint import Checkpoint
from safediff.config import preset
from safediff.data.dataset import collect

FILES = {".pt", ".resume.pt", ".csv", ".png"}


@pytest.fixture(scope="module")
def smoke_data(tmp_path_factory) -> Path:
    smoke = preset("smoke")
    robot = envs.ROBOTS["point_mass"]
    dataset = collect(robot, smoke.data, smoke.horizon(robot), seed=0, progress=False)
    return dataset.save(tmp_path_factory.mktemp("data") / "point_mass.npz")


def _train(data: Path, out: Path, processes: int, *options: str) -> None:
    """`safediff train` under torchrun (one process: without it), on the smoke preset."""
    launcher = (
        [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}"]
        if processes > 1
        else [sys.executable]
    )
    command = [*launcher, "-m", "safediff", "train", *options, "--robot", "point_mass", "--preset", "smoke"]
    result = subprocess.run(
        [*command, "--data", str(data), "--out", str(out)], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("best held-out loss") == 1  # one report, from rank 0


def _held_out(path: Path) -> np.ndarray:
    with open(path) as file:
        return np.array([float(row["held_out_loss"]) for row in csv.DictReader(file)])


@pytest.mark.slow
def test_two_gloo_processes_write_one_checkpoint_and_resume_with_another_count(smoke_data, tmp_path):
    out = tmp_path / "run"
    _train(smoke_data, out, 2, "inverse-dynamics", "--steps", "40")
    assert sorted(p.name for p in out.iterdir()) == sorted(f"inverse-dynamics{suffix}" for suffix in FILES)
    first = Checkpoint.load(out / "inverse-dynamics.pt")
    assert first.training == {
        "world_size": 2,
        "batch_per_process": 32,
        "processes": [{"from_step": 0, "world_size": 2}],
    }
    _train(smoke_data, out, 1, "inverse-dynamics", "--steps", "60", "--resume")
    _train(smoke_data, out, 2, "inverse-dynamics", "--steps", "80", "--resume")
    last = Checkpoint.load(out / "inverse-dynamics.pt")
    assert last.training["processes"] == [
        {"from_step": 0, "world_size": 2},
        {"from_step": 40, "world_size": 1},
        {"from_step": 60, "world_size": 2},
    ]
    assert [int(s) for s in np.loadtxt(out / "inverse-dynamics.csv", delimiter=",", skiprows=1)[:, 0]] == [
        20,
        40,
        60,
        80,
    ]


@pytest.mark.slow
def test_two_processes_learn_as_one_process_with_twice_the_batch(smoke_data, tmp_path):
    """DistributedDataParallel averages the gradients of two batches of 32: the held-out curve
    follows one process's at batch 64, not at batch 32 (the control that shows the difference)."""
    runs = {"two x 32": (2, "32"), "one x 64": (1, "64"), "one x 32": (1, "32")}
    curves = {}
    for name, (processes, batch) in runs.items():
        _train(smoke_data, tmp_path / name, processes, "diffusion", "--steps", "200", "--batch", batch)
        curves[name] = _held_out(tmp_path / name / "diffusion-states.csv")
    same = np.abs(curves["two x 32"] / curves["one x 64"] - 1)
    control = np.abs(curves["one x 32"] / curves["one x 64"] - 1)
    assert same.max() < 0.03, same  # measured: 1 % at most
    assert control[-5:].mean() > 3 * same[-5:].mean(), (same, control)  # measured: 10 % against 0.3 %
