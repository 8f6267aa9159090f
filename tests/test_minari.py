"""Minari: our datasets written as Minari datasets, read by Minari, and trained on."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from safediff import cli
from safediff.data import minari as minari_data
from safediff.models.checkpoint import Checkpoint
from safediff.config import preset
from safediff.data.dataset import Dataset, collect, next_states

minari = pytest.importorskip("minari")
ARRAYS = ("states", "actions", "rewards", "goals", "starts", "lengths", "test")


@pytest.fixture
def minari_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.chdir(tmp_path)  # `collect` writes a Minari dataset's coverage under runs/ of the working folder
    return tmp_path / "minari"


@pytest.fixture(scope="module", params=["point_mass", "quadrotor2d"])
def smoke_dataset(request, tmp_path_factory) -> tuple[Dataset, object]:
    smoke = preset("smoke")
    robot = envs.ROBOTS[request.param]
    path = collect(robot, smoke.data, smoke.horizon(robot), seed=0, progress=False).save(
        tmp_path_factory.mktemp("data") / f"{robot.name}.npz"
    )
    return Dataset.load(path), path


def test_next_states_simulate_the_collectors_transitions(smoke_dataset):
    dataset, _ = smoke_dataset
    robot = envs.ROBOTS[dataset.robot]
    inside = np.concatenate([np.arange(s, s + n - 1) for s, n in zip(dataset.starts, dataset.lengths)])
    simulated = next_states(robot, dataset.states[inside], dataset.actions[inside])
    np.testing.assert_allclose(simulated, dataset.states[inside + 1], atol=1e-5)  # states are stored as float32


def test_an_exported_dataset_loads_in_minari_and_back_to_the_same_arrays(smoke_dataset, minari_folder):
    dataset, _ = smoke_dataset
    dataset_id = minari_data.export(dataset)
    loaded = minari.load_dataset(dataset_id)
    env = loaded.recover_environment()
    assert env.spec.id == envs.gym_id(envs.ROBOTS[dataset.robot], "empty")
    assert loaded.total_episodes == dataset.trajectories and loaded.total_steps == len(dataset.states)
    for episode in loaded.iterate_episodes(range(5)):
        assert len(episode.observations) == len(episode.actions) + 1
        assert all(env.observation_space.contains(o) for o in episode.observations)
        assert all(env.action_space.contains(a) for a in episode.actions)
        assert episode.terminations[-1] != episode.truncations[-1] and not episode.terminations[:-1].any()
        assert np.array_equal(episode.infos["cost"], np.zeros(len(episode.observations)))  # the env's info["cost"]
    back = minari_data.load(dataset_id)
    for name in ARRAYS:
        ours, theirs = getattr(dataset, name), getattr(back, name)
        assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs), name
    assert back.metadata == dataset.metadata


def test_training_reads_a_minari_id_as_it_reads_the_npz(smoke_dataset, minari_folder, tmp_path):
    dataset, path = smoke_dataset
    assert cli.main(["export-minari", str(path), "--id", "test/smoke-v0"]) == 0
    assert cli.main(["export-minari", str(path), "--id", "test/smoke-v0"]) == 2  # exists: not replaced
    for data, out in ((str(path), tmp_path / "npz"), ("test/smoke-v0", tmp_path / "minari-run")):
        command = ["train", "inverse-dynamics", "--robot", dataset.robot, "--preset", "smoke", "--data", data]
        assert cli.main([*command, "--out", str(out), "--steps", "20"]) == 0
    from_npz, from_minari = (
        Checkpoint.load(folder / "inverse-dynamics.pt") for folder in (tmp_path / "npz", tmp_path / "minari-run")
    )
    for name, weights in from_npz.weights.items():
        assert np.array_equal(weights.numpy(), from_minari.weights[name].numpy()), name


def test_collect_writes_a_minari_dataset(minari_folder, capsys):
    command = ["collect", "--robot", "point_mass", "--preset", "smoke", "--trajectories", "4", "--format", "minari"]
    assert cli.main([*command, "--id", "test/collected-v0"]) == 0
    assert "wrote Minari dataset test/collected-v0: 4 trajectories" in capsys.readouterr().out
    assert minari.load_dataset("test/collected-v0").total_episodes == 4


def test_an_unknown_minari_id_is_a_clear_error(minari_folder, capsys):
    command = ["train", "value", "--robot", "point_mass", "--preset", "smoke", "--data", "nobody/nothing-v0"]
    assert cli.main(command) == 2
    assert "no Minari dataset 'nobody/nothing-v0' here" in capsys.readouterr().err
