"""Every output is known to be writable before any work: a location that refuses files (a path
under /proc refuses them even to root, for whom permission bits allow everything) is refused in
one line, at once, before an episode, a collection or a training step."""

from __future__ import annotations

import os
import re
import time
from dataclasses import replace

import pytest

import envs
from safediff import paths
from safediff.cli import main
from safediff.config import preset
from safediff.data.dataset import collect

UNWRITABLE = "/proc/safediff-test"  # /proc takes no new file, even from root
SMOKE = preset("smoke")
REFUSED_WITHIN = 10.0  # s: the checks take well under a second; the work they spare takes minutes


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    robot = envs.ROBOTS["point_mass"]
    dataset = collect(robot, replace(SMOKE.data, trajectories=20), SMOKE.horizon(robot), seed=0, progress=False)
    return dataset.save(tmp_path_factory.mktemp("data") / "point_mass.npz")


@pytest.fixture
def no_work(monkeypatch):
    """Every kind of work a writing command does fails the test: it must never start."""
    monkeypatch.delenv(paths.CHECKPOINTS_VARIABLE, raising=False)
    for target in (
        "envs.load",  # every episode, evaluated or recorded
        "safediff.data.dataset.collect",
        "safediff.training.trainer.train",
        "envs.gym_env.NavigationEnv",  # the first step of writing a Minari dataset
    ):
        monkeypatch.setattr(target, lambda *a, _target=target, **k: pytest.fail(f"{_target} ran before the check"))


def _refused(arguments: list[str], capsys) -> str:
    """Run the command; it must fail at once with one line; that line."""
    started = time.perf_counter()
    assert main(arguments) == 2
    assert time.perf_counter() - started < REFUSED_WITHIN
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "arguments, target",
    [
        (["video", "--out"], "clip.mp4"),
        (["collect", "--robot", "point_mass", "--preset", "smoke", "--out"], "data.npz"),
        (["evaluate", "--robot", "point_mass", "--episodes", "1", "--json"], "results.json"),
        (["evaluate", "--robot", "point_mass", "--episodes", "1", "--video"], "videos"),
        (["reproduce", "--quick", "--out"], "reproduce"),
        (["demo", "--out"], "demo"),
    ],
)
def test_an_unwritable_output_is_refused_before_any_work(arguments, target, no_work, capsys):
    line = _refused([*arguments, f"{UNWRITABLE}/{target}"], capsys)
    assert "cannot write the " in line and f"{UNWRITABLE}/{target}" in line


def test_training_into_an_unwritable_folder_is_refused_before_training(data_file, no_work, capsys):
    out = f"{UNWRITABLE}/models"
    command = ["train", "inverse-dynamics", "--robot", "point_mass", "--preset", "smoke", "--data", str(data_file)]
    line = _refused([*command, "--out", out], capsys)
    assert "cannot write the checkpoint folder" in line and out in line


@pytest.mark.parametrize(
    "arguments",
    [["collect", "--robot", "point_mass", "--preset", "smoke", "--format", "minari"], ["export-minari"]],
    ids=["collect", "export-minari"],
)
def test_an_unwritable_minari_folder_is_refused_before_any_work(arguments, data_file, no_work, monkeypatch, capsys):
    pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", f"{UNWRITABLE}/minari")
    if arguments == ["export-minari"]:
        arguments = [*arguments, str(data_file)]
    line = _refused(arguments, capsys)
    assert f"cannot write the Minari dataset folder {UNWRITABLE}/minari/safediff/point_mass/random-v0" in line


def test_an_existing_or_malformed_minari_id_is_refused_before_collecting(tmp_path, no_work, monkeypatch, capsys):
    pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    kept = tmp_path / "test" / "kept-v0" / "data" / "metadata.json"
    kept.parent.mkdir(parents=True)
    kept.write_text("an earlier dataset")
    collect_minari = ["collect", "--robot", "point_mass", "--preset", "smoke", "--format", "minari", "--id"]
    line = _refused([*collect_minari, "test/kept-v0"], capsys)
    assert "'test/kept-v0' exists" in line and "--overwrite" in line
    assert kept.read_text() == "an earlier dataset"
    for malformed in ("no-version", "test/"):
        assert f"{malformed!r} is not a Minari dataset id" in _refused([*collect_minari, malformed], capsys)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == [
        "test",
        "test/kept-v0",
        "test/kept-v0/data",
        "test/kept-v0/data/metadata.json",
    ]


# --- the probe itself ----------------------------------------------------------------------


def _read_only_locations(tmp_path) -> list:
    locations = [f"{UNWRITABLE}/deeper"]
    if os.geteuid() != 0:  # permission bits stop only other users than root
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o500)
        locations.append(folder / "deeper")
    return locations


def test_the_probe_refuses_a_location_that_takes_no_file_and_says_why(tmp_path):
    for location in _read_only_locations(tmp_path):
        with pytest.raises(
            ValueError, match=re.escape(f"cannot write the results file {location}/x.json: creating a file in")
        ):
            paths.check_output_file(f"{location}/x.json", "results file")
        with pytest.raises(ValueError, match=re.escape(f"cannot write the video folder {location}")):
            paths.check_output_folder(location, "video folder")


def test_the_probe_leaves_nothing_behind_not_even_the_folders_it_would_need(tmp_path):
    assert paths.check_output_file(tmp_path / "a" / "b" / "x.json", "results file") == tmp_path / "a" / "b" / "x.json"
    assert paths.check_output_folder(tmp_path / "c" / "d", "video folder") == tmp_path / "c" / "d"
    assert paths.check_output_file(tmp_path / "y.json", "results file") == tmp_path / "y.json"
    assert list(tmp_path.iterdir()) == []
