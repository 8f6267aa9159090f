"""Nothing lost, nothing crashes: shipped models read-only, outputs checked before any work,
damaged inputs refused with their name, a finished Gymnasium episode stays finished."""

import ctypes.util
import json
import os
import re
import subprocess
import sys
from dataclasses import replace

import gymnasium
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import envs
from envs import Layout, Obstacle, ObstacleSchedule, _gl
from safediff import paths
from safediff.cli import main
from safediff.config import preset
from safediff.data import Dataset, collect
from safediff.checkpoint import Models
from safediff.planning import PlannerConfig
from safediff.reproduce import Reproduction, Request
from safediff.train import train
from helpers import SHIPPED_ROBOTS

SMOKE = preset("smoke")
CONFIG = PlannerConfig(batch=2, warm_start=2)


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "point_mass.npz"
    return collect(
        envs.ROBOTS["point_mass"], SMOKE.data, SMOKE.horizon(envs.ROBOTS["point_mass"]), seed=0, progress=False
    ).save(path)


def _no_work(monkeypatch, module: str, name: str) -> None:
    """Replace `module.name` with a function that fails the test: the work must never start."""
    monkeypatch.setattr(f"{module}.{name}", lambda *a, **k: pytest.fail(f"{name} ran"))


# --- shipped and trained models ----------------------------------------------------------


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


def test_training_refuses_to_replace_another_runs_model_without_overwrite(data_file, tmp_path):
    folder = tmp_path / "models"
    args = [
        "train",
        "inverse-dynamics",
        "--robot",
        "point_mass",
        "--preset",
        "smoke",
        "--data",
        str(data_file),
        "--out",
        str(folder),
    ]
    assert main(args) == 0
    committed = (folder / "inverse-dynamics.pt").read_bytes()
    assert main(args) == 2
    assert (folder / "inverse-dynamics.pt").read_bytes() == committed
    assert main([*args, "--steps", "20", "--overwrite"]) == 0
    assert (folder / "inverse-dynamics.pt").read_bytes() != committed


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


# --- output paths, checked before the work ------------------------------------------------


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


def test_demo_checks_every_robots_models_before_running_any(smoke_models, tmp_path, monkeypatch):
    _no_work(monkeypatch, "safediff.demo", "run_episodes")
    root = tmp_path / "checkpoints"
    root.mkdir()
    (root / "point_mass").symlink_to(smoke_models["states"].diffusion_path.parent)
    (root / "quadrotor2d").mkdir(parents=True)
    for name in ("diffusion-states.pt", "value.pt", "inverse-dynamics.pt"):
        (root / "quadrotor2d" / name).write_bytes(b"damaged")
    from safediff.demo import DemoConfig, demo

    with pytest.raises(ValueError, match="quadrotor2d/diffusion-states.pt cannot be read"):
        demo(DemoConfig(episodes=1, robots=("point_mass", "quadrotor2d")), tmp_path / "videos", root, CONFIG)


# --- datasets ----------------------------------------------------------------------------


def _rewritten(data_file, path, **changes):
    with np.load(data_file) as file:
        arrays = {name: file[name] for name in file.files}
    arrays.update(changes)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    with open(path, "wb") as file:
        np.savez(file, **arrays)
    return path


@pytest.mark.parametrize(
    "damage, message",
    [
        ("empty", "cannot be read"),
        ("text", "cannot be read"),
        ("truncated", "cannot be read"),
        ("bit_flip", "cannot be read"),
        ("no_actions", r"lacks \['actions'\]"),
        ("short_actions", "actions has .* rows but states have"),
        ("lengths", "do not tile"),
        ("nan", "non-finite"),
    ],
)
def test_a_damaged_dataset_is_refused_with_its_name_and_what_is_wrong(data_file, tmp_path, damage, message):
    path = tmp_path / "damaged.npz"
    raw = data_file.read_bytes()
    with np.load(data_file) as file:
        states, actions, lengths = file["states"], file["actions"], file["lengths"]
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "text":
        path.write_text("states,actions\n1,2\n")
    elif damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "bit_flip":
        flipped = bytearray(raw)
        flipped[len(raw) // 3] ^= 0x10
        path.write_bytes(bytes(flipped))
    elif damage == "no_actions":
        _rewritten(data_file, path, actions=None)
    elif damage == "short_actions":
        _rewritten(data_file, path, actions=actions[:-5])
    elif damage == "lengths":
        _rewritten(data_file, path, lengths=lengths + 1)
    elif damage == "nan":
        poisoned = states.copy()
        poisoned[7, 0] = np.nan
        _rewritten(data_file, path, states=poisoned)
    with pytest.raises(ValueError, match=f"dataset {path}.*{message}"):
        Dataset.load(path)


def test_a_dataset_of_another_robot_is_refused_by_training(data_file, tmp_path):
    with pytest.raises(ValueError, match="is for robot 'point_mass', not 'quadrotor2d'"):
        train("value", envs.ROBOTS["quadrotor2d"], SMOKE, Dataset.load(data_file), tmp_path, progress=False)
    assert not any(tmp_path.iterdir())


# --- rendering backends --------------------------------------------------------------------


def _safediff(*arguments: str, gl: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "MUJOCO_GL": gl}
    return subprocess.run(
        [sys.executable, "-m", "safediff", *arguments], env=environment, capture_output=True, text=True, timeout=120
    )


def test_an_unknown_backend_still_gives_help_and_says_what_to_set():
    assert _safediff("--help", gl="bogus").returncode == 0
    video = _safediff("video", "--steps", "1", "--out", "never.mp4", gl="bogus")
    assert (
        video.returncode == 2
        and "MUJOCO_GL='bogus' is not a MuJoCo backend" in video.stderr
        and "Traceback" not in video.stderr
    )


@pytest.mark.skipif(bool(ctypes.util.find_library("OSMesa")), reason="libOSMesa is installed here")
def test_osmesa_without_its_library_still_gives_help():
    result = _safediff("--help", gl="osmesa")
    assert result.returncode == 0 and "usage: safediff" in result.stdout


def test_a_missing_library_is_named_with_how_to_get_it():
    assert "apt-get install libosmesa6" in _gl.problem_with("osmesa", find_library=lambda name: None)
    assert "libEGL" in _gl.problem_with("egl", find_library=lambda name: None if name == "EGL" else name)
    assert _gl.problem_with("egl", find_library=lambda name: name) is None


# --- Gymnasium ------------------------------------------------------------------------------


def test_gymnasium_refuses_to_step_a_finished_episode_and_never_starts_a_new_one():
    env = gymnasium.make("safediff/PointMass-Empty-v0", max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and not terminated and info["outcome"] == "timeout"
    position = env.unwrapped.dm_env.physics.robot_position()
    with pytest.raises(ResetNeeded, match=r"ended \(timeout\).*reset"):
        env.step(np.zeros(2))
    np.testing.assert_array_equal(env.unwrapped.dm_env.physics.robot_position(), position)
    observation, _ = env.reset(seed=0)
    assert env.step(np.zeros(2))[0].shape == observation.shape


def test_gymnasium_refuses_to_step_before_reset():
    env = envs.gym_env.NavigationEnv("point_mass", "empty")
    with pytest.raises(ResetNeeded, match="no episode has started"):
        env.step(np.zeros(2))


# --- reproduce cells ----------------------------------------------------------------------


def test_cells_of_other_settings_are_kept_beside_each_other(smoke_models, tmp_path):
    models = {("point_mass", "states"): smoke_models["states"]}
    first = Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    )
    files = sorted((tmp_path / "runs").glob("*.json"))
    other = Reproduction(tmp_path, replace(CONFIG, warm_start=1), models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    )
    assert len(sorted((tmp_path / "runs").glob("*.json"))) == 2
    assert json.loads(files[0].read_text())["settings"]["warm_start"] == 2 and other["settings"]["warm_start"] == 1
    assert Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    ) == {"key": json.loads(files[0].read_text())["key"], **first}


def test_a_damaged_cell_file_is_named_moved_aside_and_run_again(smoke_models, tmp_path):
    models = {("point_mass", "states"): smoke_models["states"]}
    reproduction = Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False)
    reproduction.cell(Request("point_mass", "empty", episodes=1))
    (cell,) = (tmp_path / "runs").glob("*.json")
    cell.write_text('{"key": {"robot": "point')
    with pytest.warns(UserWarning, match=f"cell file {cell}: it cannot be read.*moved to {cell}.damaged"):
        again = reproduction.cell(Request("point_mass", "empty", episodes=1))
    assert again["episodes"] == 1 and json.loads(cell.read_text())["key"]["episodes"] == 1
    assert cell.with_name(cell.name + ".damaged").read_text() == '{"key": {"robot": "point'


def test_reproduce_refuses_a_folder_whose_table_has_other_settings(smoke_models, tmp_path, monkeypatch):
    from safediff.reproduce import ReproduceConfig, reproduce

    _no_work(monkeypatch, "safediff.reproduce", "evaluate")
    (tmp_path / "table_iii.md").write_text("a table of other settings")
    config = ReproduceConfig("test", episodes=1, sweep_episodes=1, robots=("point_mass",))
    with pytest.raises(ValueError, match="no reproduce.json says how they were made.*--overwrite"):
        reproduce(config, tmp_path, smoke_models["states"].diffusion_path.parent.parent, CONFIG, progress=False)
    assert (tmp_path / "table_iii.md").read_text() == "a table of other settings"


# --- layouts -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "layout, message",
    [
        (
            Layout(ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5)]), start=(0.1, 0.0), goal=(4.0, 4.0)),
            "start .* lies inside obstacle 0",
        ),
        (
            Layout(ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5)]), start=(0.53, 0.0), goal=(4.0, 4.0)),
            r"start .* lies 0.030 m from obstacle 0.*radius 0.05",
        ),
        (
            Layout(ObstacleSchedule([Obstacle.box((1.0, 0.0), (0.5, 0.5))]), start=(-1.0, 0.0), goal=(1.0, 0.0)),
            "goal .* inside static obstacle 0",
        ),
    ],
)
def test_a_start_or_goal_inside_an_obstacle_is_refused(layout, message):
    with pytest.raises(ValueError, match=message):
        envs.load("point_mass", "static", task_kwargs={"layout": layout})


def test_a_goal_inside_a_moving_obstacle_is_allowed():
    layout = Layout(
        ObstacleSchedule([Obstacle.circle((1.0, 0.0), 0.5, velocity=(1.0, 0.0))]), start=(-2.0, 0.0), goal=(1.0, 0.0)
    )
    envs.load("point_mass", "dynamic", task_kwargs={"layout": layout}).reset()


def test_layout_files_with_the_wrong_shape_say_so(tmp_path):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps({"obstacles": {"shape": "circle", "center": [0, 0], "radius": 0.3}}))
    with pytest.raises(ValueError, match="'obstacles' must be a list of obstacle objects, got dict"):
        Layout.load(path)
    path.write_text(json.dumps([{"shape": "circle"}]))
    with pytest.raises(ValueError, match="a layout is a JSON object"):
        Layout.load(path)


def test_a_layout_with_no_room_for_a_start_blames_the_layout():
    crowded = [Obstacle.box((x, y), (0.45, 0.45)) for x in np.arange(-4.0, 4.1, 2.0) for y in np.arange(-4.0, 4.1, 2.0)]
    env = envs.load(
        "point_mass", "static", task_kwargs={"layout": Layout(ObstacleSchedule(crowded), goal=(4.9, 4.9)), "random": 0}
    )
    with pytest.raises(ValueError, match="the layout leaves no room for a start.*give the layout a 'start'"):
        env.reset()
