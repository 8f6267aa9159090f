"""The command line checks what it is given before any work: output paths, and settings out of range."""

import re

import pytest

from helpers import _no_work
from safediff.cli import main


def test_bad_output_paths_are_refused_before_any_evaluation(smoke_models, tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch, "safediff.evaluate", "evaluate")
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
    _no_work(monkeypatch, "safediff.data", "collect")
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
    _no_work(monkeypatch, "safediff.evaluate", "evaluate")
    _no_work(monkeypatch, "envs.video", "record_episode")
    assert main(arguments) == 2
    assert re.search(message, capsys.readouterr().err)
