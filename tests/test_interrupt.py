"""Ctrl-C is an answer, not a crash: one line saying what was kept and how to go on, status 130.
Training writes the resume state of the step it stopped at, and `--resume` then goes on exactly
as a run that was never stopped."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch

import envs
from safediff.models.checkpoint import read
from safediff.cli import INTERRUPTED, main
from safediff.config import preset
from safediff.data.dataset import collect

SMOKE = preset("smoke")
TRAIN = ["train", "inverse-dynamics", "--robot", "point_mass", "--preset", "smoke"]
RESUME_LINE = re.compile(
    r"safediff train: interrupted at step (\d+); the resume state is in (.+): run the same command with --resume"
)


@pytest.fixture(scope="module")
def data_file(tmp_path_factory) -> Path:
    robot = envs.ROBOTS["point_mass"]
    dataset = collect(robot, replace(SMOKE.data, trajectories=40), SMOKE.horizon(robot), seed=0, progress=False)
    return dataset.save(tmp_path_factory.mktemp("data") / "point_mass.npz")


def _train(data: Path, out: Path, steps: int, *options: str) -> list[str]:
    return [*TRAIN, "--data", str(data), "--out", str(out), "--steps", str(steps), *options]


def _run(arguments: list[str]) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "safediff", *arguments], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def _ctrl_c_once_training(arguments: list[str], started: Path) -> subprocess.CompletedProcess:
    """Run `safediff` and press Ctrl-C once the file `started` shows training under way."""
    process = subprocess.Popen(
        [sys.executable, "-m", "safediff", *arguments],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # not ignored, as in a terminal
    )
    deadline = time.monotonic() + 60
    while not started.exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.02)
    time.sleep(0.2)  # some steps past the evaluation that wrote it
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def _same_run(first: dict, second: dict) -> None:
    for part in ("network", "ema"):
        for name, weights in first[part].items():
            assert torch.equal(weights, second[part][name]), (part, name)
    for moment, values in first["optimiser"]["state"].items():
        for name, value in values.items():
            assert torch.equal(value, second["optimiser"]["state"][moment][name]), (moment, name)
    assert first["random_of_ranks"] == second["random_of_ranks"]
    assert first["log"] == second["log"]  # every evaluation's losses, the one spanning the stop included


@pytest.mark.slow
def test_ctrl_c_keeps_the_step_it_stopped_at_and_resume_goes_on_as_if_never_stopped(data_file, tmp_path, capsys):
    out = tmp_path / "run"
    resume_file = out / "inverse-dynamics.resume.pt"
    interrupted = _ctrl_c_once_training(_train(data_file, out, 100_000), resume_file)
    assert interrupted.returncode == INTERRUPTED == 130, interrupted.stderr[-3000:]
    assert "Traceback" not in interrupted.stderr
    said = [line for line in re.split(r"[\r\n]", interrupted.stderr) if line.startswith("safediff train:")]
    assert len(said) == 1 and RESUME_LINE.fullmatch(said[0]), interrupted.stderr[-3000:]
    step, where = int(RESUME_LINE.fullmatch(said[0])[1]), Path(RESUME_LINE.fullmatch(said[0])[2])
    assert where == resume_file and read(resume_file)["step"] == step >= SMOKE.training["inverse-dynamics"].eval_every

    assert main(_train(data_file, out, 100_000)) == 2  # without --resume: refused, and told of --resume
    assert f"add --resume to continue the run in {resume_file}" in capsys.readouterr().err

    steps = step + 30
    resumed = _run(_train(data_file, out, steps, "--resume"))
    assert f"{step}/{steps}" in resumed.stderr  # the bar starts at the step it stopped at
    _run(_train(data_file, tmp_path / "never stopped", steps))
    finished, never_stopped = read(resume_file), read(tmp_path / "never stopped" / "inverse-dynamics.resume.pt")
    assert finished["step"] == never_stopped["step"] == steps and finished["log"][-1]["step"] == steps
    _same_run(finished, never_stopped)


def test_ctrl_c_while_collecting_says_nothing_was_half_written(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("safediff.data.dataset.collect", interrupted)
    out = tmp_path / "data.npz"
    assert main(["collect", "--robot", "point_mass", "--preset", "smoke", "--out", str(out)]) == INTERRUPTED
    assert capsys.readouterr().err.splitlines() == [
        "safediff collect: interrupted; every file it reported writing is complete and no other was written "
        "(files are written whole)"
    ]
    assert not out.exists()


def test_ctrl_c_while_reproducing_counts_the_cells_kept(tmp_path, monkeypatch, capsys):
    def two_cells_then_interrupted(config, out, *args, **kwargs):
        for name in ("first", "second"):
            (out / "runs").mkdir(parents=True, exist_ok=True)
            (out / "runs" / f"{name}.json").write_text("{}")
        raise KeyboardInterrupt

    monkeypatch.setattr("safediff.reproduce.driver.reproduce", two_cells_then_interrupted)
    out = tmp_path / "reproduce"
    assert main(["reproduce", "--quick", "--out", str(out)]) == INTERRUPTED
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"safediff reproduce: interrupted; the 2 cells already written in {out / 'runs'} are kept and the same "
        "command goes on from them"
    )


def test_ctrl_c_while_writing_a_minari_dataset_keeps_the_one_it_replaces(tmp_path, monkeypatch, capsys):
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    command = ["collect", "--robot", "point_mass", "--preset", "smoke", "--format", "minari", "--id", "test/kept-v0"]
    assert main([*command, "--trajectories", "4"]) == 0
    written = minari.create_dataset_from_buffers

    def half_written(dataset_id, *args, **kwargs):
        written(dataset_id, *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(minari, "create_dataset_from_buffers", half_written)
    assert main([*command, "--trajectories", "6", "--overwrite"]) == INTERRUPTED
    assert "interrupted" in capsys.readouterr().err
    assert minari.load_dataset("test/kept-v0").total_episodes == 4
    assert [p.name for p in (tmp_path / "test").iterdir() if p.name.startswith(".")] == []  # nothing set aside left
