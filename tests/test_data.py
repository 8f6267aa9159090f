"""Offline data: determinism, layout of the file, the split, replay through the benchmark's task, and
damaged files refused with their name."""

import numpy as np
import pytest

import envs
from safediff.config import preset
from safediff.data.dataset import Dataset, collect

SMOKE = preset("smoke")


@pytest.fixture(scope="module", params=sorted(envs.ROBOTS))
def dataset(request, tmp_path_factory) -> Dataset:
    robot = envs.ROBOTS[request.param]
    path = tmp_path_factory.mktemp("data") / f"{robot.name}.npz"
    collect(robot, SMOKE.data, SMOKE.horizon(robot), seed=3, progress=False).save(path)
    return Dataset.load(path)


def test_shapes_boundaries_and_split(dataset):
    robot = envs.ROBOTS[dataset.robot]
    rows = len(dataset.states)
    assert dataset.states.shape == (rows, robot.state_dim) and dataset.actions.shape == (rows, robot.action_dim)
    assert dataset.rewards.shape == (rows,) and dataset.goals.shape == (dataset.trajectories, 2)
    assert dataset.trajectories == SMOKE.data.trajectories
    assert np.all(dataset.lengths >= SMOKE.horizon(robot))
    np.testing.assert_array_equal(dataset.starts[1:], np.cumsum(dataset.lengths)[:-1])
    assert dataset.test.sum() == round(0.1 * dataset.trajectories)
    low, high = robot.state_bounds
    assert np.all((dataset.states >= low - 1e-6) & (dataset.states <= high + 1e-6))
    assert np.all(robot.actions.contains(dataset.actions.astype(np.float64), tolerance=1e-6))
    goals = np.repeat(dataset.goals, dataset.lengths, axis=0)
    np.testing.assert_allclose(
        dataset.rewards, -np.sum((dataset.states[:, list(robot.position_indices)] - goals) ** 2, axis=1), rtol=1e-5
    )
    assert dataset.metadata["robot"] == robot.name and dataset.metadata["seed"] == 3


def test_windows_stay_inside_one_trajectory_of_their_split(dataset):
    horizon = SMOKE.horizon(envs.ROBOTS[dataset.robot])
    owner = np.repeat(np.arange(dataset.trajectories), dataset.lengths)
    for test in (False, True):
        first = dataset.windows(horizon, test)
        assert np.all(owner[first] == owner[first + horizon - 1])
        assert np.all(dataset.test[owner[first]] == test)
    assert len(dataset.windows(horizon, False)) == np.sum((dataset.lengths - horizon + 1)[~dataset.test])


def test_same_seed_same_file(dataset, tmp_path):
    robot = envs.ROBOTS[dataset.robot]
    again = collect(robot, SMOKE.data, SMOKE.horizon(robot), seed=3, progress=False).save(tmp_path / "again.npz")
    assert Dataset.load(again).fingerprint == dataset.fingerprint
    other = collect(robot, SMOKE.data, SMOKE.horizon(robot), seed=4, progress=False)
    assert not np.array_equal(other.states[:10], dataset.states[:10])


def test_stored_actions_replay_to_the_stored_states(dataset):
    """The data follow the environments' dynamics: replay through the dm_control task."""
    robot = envs.ROBOTS[dataset.robot]
    env = envs.load(
        robot.name,
        "empty",
        task_kwargs={"initial_state": "random", "goal_radius": 1e-9, "max_steps": 10_000, "random": 0},
    )
    for i in range(5):
        rows = slice(dataset.starts[i], dataset.starts[i] + dataset.lengths[i])
        states, actions = dataset.states[rows].astype(np.float64), dataset.actions[rows].astype(np.float64)
        env.reset()
        env.physics.set_robot_state(states[0])
        replayed = [env.physics.robot_state()]
        for action in actions[:-1]:
            replayed.append(env.step(action).observation["state"])
        np.testing.assert_allclose(np.array(replayed), states, atol=2e-5)


def test_missing_and_corrupt_datasets_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.npz"):
        Dataset.load(tmp_path / "nothing.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a dataset")
    with pytest.raises(ValueError, match="corrupt.npz"):
        Dataset.load(corrupt)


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
