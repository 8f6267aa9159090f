"""Faults while sweeping: two reproduce runs into one folder at once, a claim left by a process that
ended, a Ray worker killed in the middle of a cell. Every cell ends written once, equal to a lone run's."""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

import safediff.reproduce.cache
from envs.files import write_atomically
from safediff.reproduce import cluster
from safediff.reproduce.claims import Claim
from safediff.planning import PlannerConfig
from safediff.reproduce.cache import Reproduction, Request
from safediff.reproduce.driver import reproduce, requests
from helpers import tiny_reproduction

CONFIG = PlannerConfig(batch=16, warm_start=2, trace=False)  # untraced: tracing costs more than these short episodes
SHORT = 6
TIMINGS = ("latency_ms",)  # wall time, the one thing that differs between two runs of a cell
# The smallest reproduce: Table III's 2 cells and Fig. 2's 3 more, of one short episode each.
TINY = tiny_reproduction(SHORT)


def _checkpoints(smoke_models) -> Path:
    return smoke_models["states"].diffusion_path.parent.parent


@pytest.fixture(scope="module")
def alone(smoke_models, tmp_path_factory) -> Path:
    """TINY reproduced by one run alone, with this process's threads (as the runs it is compared with)."""
    folder = tmp_path_factory.mktemp("alone")
    reproduce(TINY, folder, _checkpoints(smoke_models), CONFIG, progress=False)
    return folder


def _cells(folder: Path) -> dict[str, dict]:
    """Every cell file of a reproduce folder, without its wall times."""
    return {
        path.name: {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMINGS}
        for path in sorted((folder / "runs").glob("*.json"))
    }


def _leftovers(folder: Path) -> list[Path]:
    return [*folder.rglob("*.claim"), *folder.rglob(".*partial*")]


def _reproduce_logging_cells(out: Path, checkpoints: Path, threads: int, log: Path, ready: Path, index: int) -> None:
    """One of the concurrent runs: logs every cell it evaluates, and starts when both are ready."""
    torch.set_num_threads(threads)
    evaluate_cell = safediff.reproduce.cache._evaluate_cell

    def logged(models, scenario, planner, *rest, **options):
        with open(log, "a") as file:
            file.write(f"{scenario} {planner.method} B{planner.batch} s{planner.scale:g}\n")
        return evaluate_cell(models, scenario, planner, *rest, **options)

    safediff.reproduce.cache._evaluate_cell = logged
    (ready / str(index)).touch()
    while len(list(ready.iterdir())) < 2:
        time.sleep(0.01)
    reproduce(TINY, out, checkpoints, CONFIG, progress=False)


@pytest.mark.slow
def test_two_runs_into_one_folder_at_once_evaluate_every_cell_once(smoke_models, alone, tmp_path):
    checkpoints, out, log, ready = _checkpoints(smoke_models), tmp_path / "shared", tmp_path / "log", tmp_path / "ready"
    ready.mkdir()
    spawn = multiprocessing.get_context("spawn")
    runs = [
        spawn.Process(
            target=_reproduce_logging_cells, args=(out, checkpoints, torch.get_num_threads(), log, ready, index)
        )
        for index in range(2)
    ]
    for run in runs:
        run.start()
    for run in runs:
        run.join(timeout=180)
    assert [run.exitcode for run in runs] == [0, 0]
    evaluated = log.read_text().splitlines()
    assert len(_cells(alone)) == 5 and len(evaluated) == 5 and len(set(evaluated)) == 5  # none twice
    assert _cells(out) == _cells(alone)
    assert not _leftovers(out)
    for name in ("table_iii.md", "reproduce.json", "index.html"):
        assert (out / name).read_text() == (alone / name).read_text()


def test_two_writers_of_one_file_at_once_each_replace_it_whole(tmp_path):
    """Two runs write one table or figure at once: neither renames the other's half-written file."""
    path = tmp_path / "fig.png"

    def first(partial: Path) -> None:
        with open(partial, "w") as file:
            file.write("first, ")
            write_atomically(path, lambda other: other.write_text("second"))  # the other run, meanwhile
            file.write("whole")

    write_atomically(path, first)
    assert path.read_text() == "first, whole" and not _leftovers(tmp_path)


def test_a_claim_left_by_a_process_that_ended_is_taken_over(smoke_models, tmp_path):
    reproduction = Reproduction(tmp_path, CONFIG, {("point_mass", "states"): smoke_models["states"]}, SHORT, False)
    request = Request("point_mass", "empty", episodes=1)
    cell, _ = reproduction.resolve(request)
    ended = subprocess.Popen([sys.executable, "-c", ""])
    ended.wait()  # its pid names no process now
    result = tmp_path / "runs" / f"{cell.name}.json"
    result.parent.mkdir()
    claim = Claim.file(result)
    claim.write_text(json.dumps({"host": socket.gethostname(), "pid": ended.pid, "since": "2025-01-01 00:00:00"}))
    with pytest.warns(UserWarning, match=f"taking over the claim of pid {ended.pid} on host .*which ended before"):
        summary = reproduction.cell(request)
    assert summary["episodes"] == 1 and json.loads(result.read_text())["key"] == cell.key()
    assert not claim.exists()


def test_an_interrupted_cell_leaves_no_claim(smoke_models, tmp_path, monkeypatch):
    def interrupted(*arguments, **options):
        raise KeyboardInterrupt

    monkeypatch.setattr(safediff.reproduce.cache, "_evaluate_cell", interrupted)
    reproduction = Reproduction(tmp_path, CONFIG, {("point_mass", "states"): smoke_models["states"]}, SHORT, False)
    with pytest.raises(KeyboardInterrupt):
        reproduction.cell(Request("point_mass", "empty", episodes=1))
    assert list((tmp_path / "runs").iterdir()) == []


def test_a_cell_another_process_holds_is_passed_over_then_read_back(smoke_models, tmp_path):
    reproduction = Reproduction(tmp_path, CONFIG, {("point_mass", "states"): smoke_models["states"]}, SHORT, False)
    held, free = Request("point_mass", "empty", episodes=1), Request("point_mass", "dynamic", episodes=1)
    (held_cell, _), (free_cell, _) = map(reproduction.resolve, (held, free))
    runs = tmp_path / "runs"
    runs.mkdir()
    # A second open claim file: to flock, and so to the Reproduction, another process's claim.
    claim = Claim.take(runs / f"{held_cell.name}.json")
    theirs = {"key": held_cell.key(), "episodes": 1, "written by": "the other process"}

    def other_process() -> None:
        """Writes the held cell once the free one is written (the run was not kept waiting), then lets go."""
        deadline = time.monotonic() + 60
        while not (runs / f"{free_cell.name}.json").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        (runs / f"{held_cell.name}.json").write_text(json.dumps(theirs))
        claim.release()

    thread = threading.Thread(target=other_process)
    thread.start()
    try:
        first, second = reproduction.cells([held, free])
    finally:
        thread.join()
    assert first == theirs  # read back, not evaluated again
    assert (second["scenario"], second["episodes"]) == ("dynamic", 1)
    assert not _leftovers(tmp_path)


@pytest.mark.slow
def test_on_ray_a_killed_worker_runs_again_and_a_held_cell_is_left_to_its_holder(
    smoke_models, alone, tmp_path, monkeypatch
):
    checkpoints, out, log = _checkpoints(smoke_models), tmp_path / "ray", tmp_path / "log"
    killed = tmp_path / "killed"
    evaluate_cell = safediff.reproduce.cache._evaluate_cell

    def dies_once(models, scenario, planner, *rest):
        """In a Ray worker: the first cell to get here is evaluated, then its worker dies before returning it."""
        with open(log, "a") as file:
            file.write(f"{scenario} {planner.method}\n")
        summary = evaluate_cell(models, scenario, planner, *rest)
        try:
            os.close(os.open(killed, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            return summary
        os._exit(1)

    monkeypatch.setattr(safediff.reproduce.cache, "_evaluate_cell", dies_once)
    reproduction = Reproduction(out, CONFIG, {("point_mass", "states"): smoke_models["states"]}, SHORT, False)
    held_cell, _ = reproduction.resolve(Request("point_mass", "static", method="diffuser", episodes=1))
    (out / "runs").mkdir(parents=True)
    held = Claim.take(out / "runs" / f"{held_cell.name}.json")  # as another process's claim
    with cluster.session(cluster.LOCAL):
        reproduction.run_missing(requests(TINY), cluster.LOCAL)
        evaluated = log.read_text().splitlines()
        assert killed.exists() and len(evaluated) == 5 and len(set(evaluated)) == 4  # the killed one twice
        assert "static diffuser" not in evaluated
        assert sorted(_cells(out)) == sorted(set(_cells(alone)) - {held.path.stem})  # all but the held one
        held.release()
        reproduce(TINY, out, checkpoints, CONFIG, progress=False, ray=cluster.LOCAL)
    assert log.read_text().splitlines()[5:] == ["static diffuser"]
    assert _cells(out) == _cells(alone)
    assert not _leftovers(out)
