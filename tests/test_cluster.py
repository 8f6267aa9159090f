"""Ray: reproduce cells and evaluation chunks give what a local run gives, file by file."""

from __future__ import annotations

import json
import sys

import pytest

from safediff import cli
from safediff.reproduce import cluster
from safediff.evaluation.episodes import evaluate
from safediff.planning import PlannerConfig
from safediff.reproduce.driver import reproduce
from helpers import tiny_reproduction

pytest.importorskip("ray")

# The default B (kernels choose their summation order by shape); untraced: tracing costs more than these episodes.
CONFIG = PlannerConfig(batch=16, warm_start=2, trace=False)
SHORT = 6
TIMINGS = ("latency_ms",)  # wall time, the one thing that differs between runs


def _without_timings(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMINGS}


pytestmark = pytest.mark.xdist_group("ray")  # one worker runs them in order, so that they share one Ray


@pytest.fixture(scope="module")
def local_ray():
    """A Ray on this machine for this module's tests that run on Ray (it takes 10-20 s to start), shut
    down after the last; the tests that need no Ray come first."""
    with cluster.session(cluster.LOCAL) as ray:
        yield ray


def test_an_unreachable_ray_address_is_a_clear_error(smoke_models, capsys):
    checkpoints = str(smoke_models["states"].diffusion_path.parent)
    code = cli.main(
        ["evaluate", "--robot", "point_mass", "--models", checkpoints, "--episodes", "1", "--ray", "127.0.0.1:9"]
    )
    assert code == 2
    assert "cannot connect to the Ray cluster at '127.0.0.1:9'" in capsys.readouterr().err


def test_ray_missing_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    assert cli.main(["reproduce", "--ray", "--out", "unused"]) == 2
    assert f"install it with {cluster.INSTALL}" in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_on_ray_writes_the_same_cells_as_a_local_run(smoke_models, tmp_path, local_ray):
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    config = tiny_reproduction(SHORT, episodes=2, videos=True)
    local, remote = tmp_path / "local", tmp_path / "ray"
    reproduce(config, local, checkpoints, CONFIG, progress=False)
    reproduce(config, remote, checkpoints, CONFIG, progress=False, ray=cluster.LOCAL)
    cells = sorted(p.name for p in (local / "runs").glob("*.json"))
    assert len(cells) == 5  # Table III: empty and dynamic; Fig. 2: static and dynamic, twice; one shared
    assert cells == sorted(p.name for p in (remote / "runs").glob("*.json"))
    for name in cells:
        ours, theirs = (json.loads((folder / "runs" / name).read_text()) for folder in (local, remote))
        assert _without_timings(ours) == _without_timings(theirs)
    assert (local / "table_iii.md").read_text() == (remote / "table_iii.md").read_text()
    again = {p.name: p.stat().st_mtime_ns for p in (remote / "runs").glob("*.json")}
    reproduce(config, remote, checkpoints, CONFIG, progress=False, ray=cluster.LOCAL)
    assert {p.name: p.stat().st_mtime_ns for p in (remote / "runs").glob("*.json")} == again  # none rerun


@pytest.mark.slow
def test_evaluation_in_chunks_on_ray_equals_one_process(smoke_models, local_ray):
    models = smoke_models["states"]
    alone = evaluate(models, "dynamic", CONFIG, 5, seed=3, max_steps=SHORT, progress=False)
    chunked = evaluate(
        models,
        "dynamic",
        CONFIG,
        5,
        seed=3,
        max_steps=SHORT,
        progress=False,
        runner=cluster.episode_runner(chunks=3),
    )
    assert _without_timings(chunked) == _without_timings(alone)
    assert [row["seed"] for row in chunked["per_episode"]] == [3, 4, 5, 6, 7]


@pytest.mark.slow
def test_evaluate_command_with_ray_writes_the_summary_of_one_process(smoke_models, tmp_path, local_ray):
    checkpoints = str(smoke_models["states"].diffusion_path.parent)
    command = ["evaluate", "--robot", "point_mass", "--models", checkpoints, "--episodes", "3", "--max-steps"]
    assert cli.main([*command, str(SHORT), "--json", str(tmp_path / "alone.json")]) == 0
    assert cli.main([*command, str(SHORT), "--json", str(tmp_path / "ray.json"), "--ray"]) == 0
    alone, chunked = (json.loads((tmp_path / name).read_text()) for name in ("alone.json", "ray.json"))
    assert _without_timings(alone) == _without_timings(chunked)
