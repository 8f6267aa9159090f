"""The command line: what it is given is checked before any work (output paths, settings out of range),
printed numbers are rounded while the JSON keeps every digit, and --version."""

import importlib.metadata
import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

import safediff
from helpers import _no_work
from safediff.reproduce.tables import wilson
from safediff.cli import main


def test_bad_output_paths_are_refused_before_any_evaluation(smoke_models, tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch, "safediff.evaluation.episodes", "evaluate")
    folder = str(smoke_models["states"].diffusion_path.parent)
    evaluate = ["evaluate", "--robot", "point_mass", "--episodes", "1", "--models", folder]
    existing = tmp_path / "a_file"
    existing.write_text("kept")
    assert main([*evaluate, "--json", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main([*evaluate, "--video", str(existing)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main([*evaluate, "--json", str(existing / "out.json")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main([*evaluate, "--json", str(existing)]) == 2
    assert "--overwrite" in capsys.readouterr().err and existing.read_text() == "kept"


def test_collect_refuses_a_folder_or_an_existing_dataset_before_collecting(tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch, "safediff.data.dataset", "collect")
    assert main(["collect", "--robot", "point_mass", "--preset", "smoke", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    existing = tmp_path / "kept.npz"
    existing.write_bytes(b"an earlier dataset")
    assert main(["collect", "--robot", "point_mass", "--preset", "smoke", "--out", str(existing)]) == 2
    assert existing.read_bytes() == b"an earlier dataset"


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["evaluate", "--robot", "point_mass", "--episodes", "0"], "--episodes must be at least 1, got 0"),
        (["evaluate", "--robot", "point_mass", "--episodes", "-3"], "--episodes must be at least 1, got -3"),
        (["evaluate", "--robot", "point_mass", "--max-steps", "0"], r"--max-steps must be in \[1, 100\]"),
        (["video", "--steps", "-2"], "--steps must be at least 1"),
        (["video", "--width", "0"], "--width must be an even number"),
        (["video", "--out", "clip.avi"], r"must end in one of \['.mp4', '.gif'\]"),
        (["demo", "--episodes", "0"], "--episodes must be at least 1"),
        (["reproduce", "--sweep-episodes", "0"], "--sweep-episodes must be at least 1"),
    ],
)
def test_out_of_range_settings_say_the_valid_range_before_any_work(arguments, message, monkeypatch, capsys):
    _no_work(monkeypatch, "safediff.evaluation.episodes", "evaluate")
    _no_work(monkeypatch, "envs.video", "record_episode")
    assert main(arguments) == 2
    assert re.search(message, capsys.readouterr().err)


def test_evaluate_prints_rounded_numbers_and_its_failures_and_writes_every_digit(
    smoke_models, tmp_path, monkeypatch, capsys
):
    episodes = [
        {"seed": 0, "outcome": "success", "steps": 10, "fallback_steps": 0},
        {"seed": 1, "outcome": "collision", "steps": 7, "fallback_steps": 3},
        {"seed": 2, "outcome": "timeout", "steps": 100, "fallback_steps": 0},
    ]
    summary = {"success_rate": 1 / 3, "episodes": 3, "mean_timesteps": 70 / 3, "per_episode": episodes}
    summary |= {"collisions": 1, "out_of_bounds": 0, "timeouts": 1, "cost": {"mean": 1 / 3, "violation_rate": 1 / 3}}
    monkeypatch.setattr("safediff.evaluation.episodes.evaluate", lambda *a, **k: summary)
    out = tmp_path / "result.json"
    folder = str(smoke_models["states"].diffusion_path.parent)
    assert main(["evaluate", "--robot", "point_mass", "--models", folder, "--episodes", "3", "--json", str(out)]) == 0
    low, high = wilson(1, 3)
    assert (
        f"point_mass dynamic projection states: success_rate 0.33 [{low:.2f}, {high:.2f}] (95 % CI), "
        "mean_timesteps 23.3, collisions 1, out_of_bounds 0, timeouts 1, cost 0.33 per episode, violation_rate 0.33\n"
        "2 of 3 episodes failed:\n"
        "  seed 1: collision at step 7, 3 fallback steps\n"
        "  seed 2: timeout at step 100, 0 fallback steps\n"
    ) in capsys.readouterr().out
    assert json.loads(out.read_text())["success_rate"] == 1 / 3


def test_version_prints_the_packages_version_kept_in_one_place(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["--version"])
    assert exit.value.code == 0
    assert capsys.readouterr().out == f"safediff {safediff.__version__}\n"
    assert importlib.metadata.version("safediff") == safediff.__version__  # what pip installed
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert "version" not in project["project"] and project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "safediff.__version__"}


def test_train_takes_the_trajectory_kind_as_evaluate_spells_it(tmp_path, monkeypatch, capsys):
    """`train --trajectory` reaches the training; the old `--actions` is refused, naming the new spelling."""
    trained = []
    monkeypatch.setattr("safediff.commands._load_dataset", lambda data: None)
    checkpoint = SimpleNamespace(held_out_loss=0.0, step=0)
    monkeypatch.setattr(
        "safediff.training.trainer.train", lambda *a, trajectory, **k: trained.append(trajectory) or checkpoint
    )
    train = ["train", "diffusion", "--robot", "point_mass", "--out", str(tmp_path / "ck")]
    assert main([*train, "--trajectory", "states-actions"]) == 0
    assert main(train) == 0
    assert trained == ["states-actions", "states"]
    capsys.readouterr()
    assert main([*train, "--actions"]) == 2
    error = capsys.readouterr().err
    assert "--trajectory states-actions" in error and len(error.splitlines()) == 1
    assert len(trained) == 2


def test_collect_with_a_recipe_reports_its_coverage_and_inspect_shows_it_again_without_overwriting(tmp_path, capsys):
    data = tmp_path / "held.npz"
    collect = ["collect", "--robot", "point_mass", "--preset", "smoke", "--trajectories", "20"]
    assert main([*collect, "--exploration", "held,hold=3", "--out", str(data)]) == 0
    printed = capsys.readouterr().out
    assert "coverage of 20 trajectories of point_mass (held actions)" in printed
    measured = json.loads((tmp_path / "held.coverage.json").read_text())
    assert measured["exploration"] == {"recipe": "held", "hold": 3, "controls": "acting"}
    assert (tmp_path / "held.coverage.png").stat().st_size > 0
    assert main(["inspect", str(data)]) == 2  # its coverage files exist: refused, nothing replaced
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main(["inspect", str(data), "--out", str(tmp_path / "again")]) == 0
    assert json.loads((tmp_path / "again.coverage.json").read_text()) == measured
    with pytest.raises(SystemExit):  # argparse's refusal of the option, before anything runs
        main([*collect, "--exploration", "brown", "--out", str(tmp_path / "b.npz")])
    assert "not one of" in capsys.readouterr().err and not (tmp_path / "b.npz").exists()
