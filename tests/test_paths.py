"""Where models are found (the shipped ones, `SAFEDIFF_CHECKPOINTS`, a folder given relative to the
working directory; --checkpoints a folder of robot folders everywhere, --models one robot's) and which
are never written: the shipped checkpoints and any copy marked read-only."""

import json

import pytest

import envs
from helpers import SHIPPED_ROBOTS
from safediff import paths
from safediff.models.checkpoint import Models
from safediff.cli import main
from safediff.config import preset
from safediff.data.dataset import Dataset
from safediff.training.trainer import train

SMOKE = preset("smoke")


def test_shipped_models_are_found_from_any_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(paths.CHECKPOINTS_VARIABLE, raising=False)
    for robot in SHIPPED_ROBOTS:
        folder = paths.robot_checkpoints(robot)
        assert paths.is_shipped(folder)
        assert Models.load(folder, robot, "states").diffusion.step > 0


def test_the_checkpoints_variable_is_used_and_a_missing_folder_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.CHECKPOINTS_VARIABLE, str(tmp_path))
    (tmp_path / "point_mass").mkdir()
    assert paths.robot_checkpoints("point_mass") == tmp_path / "point_mass"
    with pytest.raises(
        FileNotFoundError, match=f"{tmp_path / 'quadrotor2d'}.*does not exist.*{paths.CHECKPOINTS_VARIABLE}"
    ):
        paths.robot_checkpoints("quadrotor2d")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="relative to the working directory"):
        paths.robot_checkpoints("point_mass", folder="elsewhere")


def test_the_shipped_checkpoints_are_read_only_even_with_overwrite(data_file, capsys):
    shipped = paths.SHIPPED_CHECKPOINTS / paths.SHIPPED_PRESET / "point_mass"
    before = {p: p.stat().st_mtime_ns for p in shipped.iterdir()}
    args = [
        "train",
        "value",
        "--robot",
        "point_mass",
        "--preset",
        "smoke",
        "--data",
        str(data_file),
        "--out",
        str(shipped),
        "--overwrite",
    ]
    assert main(args) == 2
    assert "shipped checkpoints" in capsys.readouterr().err
    with pytest.raises(ValueError, match="shipped checkpoints"):
        train(
            "value", envs.ROBOTS["point_mass"], SMOKE, Dataset.load(data_file), shipped, overwrite=True, progress=False
        )
    assert {p: p.stat().st_mtime_ns for p in shipped.iterdir()} == before


def test_a_copy_of_the_shipped_checkpoints_is_read_only_too(data_file, tmp_path):
    (tmp_path / paths.READ_ONLY_MARKER).write_text("shipped")
    with pytest.raises(ValueError, match="shipped checkpoints"):
        train(
            "value",
            envs.ROBOTS["point_mass"],
            SMOKE,
            Dataset.load(data_file),
            tmp_path / "cpu" / "point_mass",
            overwrite=True,
            progress=False,
        )
    assert not (tmp_path / "cpu").exists()


def test_evaluate_reads_a_folder_of_robot_folders_from_checkpoints(smoke_models, tmp_path, capsys):
    root = smoke_models["states"].diffusion_path.parent.parent
    out = tmp_path / "result.json"
    command = ["evaluate", "--robot", "point_mass", "--episodes", "1", "--max-steps", "2", "--json", str(out)]
    assert main([*command, "--checkpoints", str(root)]) == 0
    assert json.loads(out.read_text())["episodes"] == 1


def test_one_robots_folder_as_checkpoints_is_refused_with_the_new_spelling(smoke_models, monkeypatch, capsys):
    monkeypatch.setattr("safediff.evaluation.episodes.evaluate", lambda *a, **k: pytest.fail("evaluate ran"))
    folder = smoke_models["states"].diffusion_path.parent
    assert main(["evaluate", "--robot", "point_mass", "--checkpoints", str(folder)]) == 2
    assert (
        f"{folder} is one robot's checkpoint folder; pass --models {folder} "
        "(--checkpoints is a folder with one folder per robot)"
    ) in capsys.readouterr().err
    with pytest.raises(
        ValueError, match=f"one robot's checkpoint folder; pass the folder that holds it.*{folder.parent}"
    ):
        paths.checkpoint_root(folder)  # demo and reproduce
    monkeypatch.setenv(paths.CHECKPOINTS_VARIABLE, str(folder))
    with pytest.raises(ValueError, match=f"set \\${paths.CHECKPOINTS_VARIABLE} to the folder that holds it"):
        paths.checkpoint_root()


def test_evaluate_takes_models_or_checkpoints_not_both(smoke_models, capsys):
    folder = smoke_models["states"].diffusion_path.parent
    with pytest.raises(SystemExit):
        main(["evaluate", "--robot", "point_mass", "--models", str(folder), "--checkpoints", str(folder.parent)])
    assert "not allowed with argument" in capsys.readouterr().err
