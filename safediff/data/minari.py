"""Our datasets as Minari datasets (Farama's standard for offline RL datasets), and back.

Minari is optional (`pip install "safediff[minari]"`). A trajectory becomes one episode of the
Gymnasium environment `safediff/<Title>-Empty-v0` (recorded as the dataset's environment, so
`dataset.recover_environment()` makes it):

- observations: the environment's flat observation (`envs.gym_env`): the state, the
  trajectory's goal, and the empty scenario's obstacle slots; one more than actions, as Minari
  asks. Our rows hold the state before each action; the state after the last one is simulated
  again on the benchmark's model (`safediff.data.dataset.next_states`).
- actions: the actions applied; rewards: the environment's, -|p_t+1 - g|^2 after each step;
  infos["reward_at_state"]: our convention, r_t = -|p_t - g|^2 at each observation's state
  (the rewards are its values shifted by one step).
- terminated: the trajectory reached its goal or left the state set; truncated: it reached the
  collector's length limit.
- infos["held_out"]: whether the trajectory is in our held-out split.
- infos["cost"]: the safe-RL cost of each observation's step (the Gymnasium environment's
  `info["cost"]`: 1.0 where the robot touched an obstacle in the step that led there, 0.0 at the
  first observation, which no step led to); all zero, since the data have no obstacles.

Reading one back gives the arrays of the `.npz` it was made from, exactly (float32 values
survive Minari's float64); the collector's metadata travel in the dataset's metadata.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from types import ModuleType

import numpy as np

import envs
from safediff.data.dataset import Dataset, exploration_record, next_states
from safediff.paths import check_output_folder

INSTALL = 'pip install "safediff[minari]"'
SCENARIO = "empty"  # random-action data have no obstacles
METADATA_KEY = "safediff_metadata"
DATASETS_VARIABLE = "MINARI_DATASETS_PATH"


def require_minari() -> ModuleType:
    try:
        import minari
    except ImportError:
        raise ValueError(f"Minari datasets need Minari, which is not installed; install it with {INSTALL}") from None
    return minari


def default_id(robot: str) -> str:
    return f"safediff/{robot}/random-v0"


def datasets_folder() -> Path:
    """Where Minari keeps its datasets, found by Minari's rule without making the folder, as
    Minari's own lookup does."""
    return Path(os.environ.get(DATASETS_VARIABLE, os.path.join(os.path.expanduser("~"), ".minari", "datasets")))


def check_id(dataset_id: str | None, robot: str, overwrite: bool = False) -> str:
    """The id `export` would write (default `default_id`), refused before any work if Minari
    would refuse it after: malformed, existing without `overwrite`, or not writable there."""
    require_minari()
    from minari.dataset.minari_dataset import parse_dataset_id

    dataset_id = dataset_id or default_id(robot)
    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):  # Minari's parser raises TypeError for an id without its version
        raise ValueError(
            f"{dataset_id!r} is not a Minari dataset id; give one of the form namespace/name-vN, e.g. "
            f"{default_id(robot)!r}"
        ) from None
    folder = datasets_folder() / dataset_id
    if folder.exists() and not overwrite:
        raise ValueError(
            f"a Minari dataset {dataset_id!r} exists in {folder}; pass --overwrite to replace it, or give --id"
        )
    check_output_folder(folder, "Minari dataset folder")
    return dataset_id


def export(dataset: Dataset, dataset_id: str | None = None, overwrite: bool = False) -> str:
    """Write `dataset` as the Minari dataset `dataset_id` (default `default_id`); returns the id.
    An existing dataset of that id is replaced only with `overwrite`, and kept if the writing
    fails or is interrupted: Minari writes a dataset in place, file by file."""
    minari = require_minari()
    from minari.data_collector import EpisodeBuffer

    robot = envs.robot_spec(dataset.robot)
    dataset_id = check_id(dataset_id, robot.name, overwrite)
    from envs.gym_env import NavigationEnv  # here: it renders, and the command line's --help imports this module

    env = NavigationEnv(robot.name, SCENARIO)
    obstacle_slots = env.reset(seed=0)[0][robot.state_dim + 2 :]  # constant without obstacles
    ends = dataset.starts + dataset.lengths - 1
    final = next_states(robot, dataset.states[ends], dataset.actions[ends]).astype(np.float32)
    low, high = robot.state_bounds
    position = list(robot.position_indices)
    goal_radius = dataset.metadata["goal_radius"]
    episodes = []
    for i, (start, length) in enumerate(zip(dataset.starts, dataset.lengths)):
        states = np.concatenate([dataset.states[start : start + length], final[i : i + 1]]).astype(np.float64)
        goal = np.broadcast_to(dataset.goals[i].astype(np.float64), (length + 1, 2))
        observations = np.concatenate(
            [states, goal, np.broadcast_to(obstacle_slots, (length + 1, len(obstacle_slots)))], 1
        )
        final_reward = -np.sum((states[-1, position] - goal[-1]) ** 2)
        reward_at = np.append(dataset.rewards[start : start + length].astype(np.float64), final_reward)
        reached = np.linalg.norm(states[-1, position] - goal[-1]) <= goal_radius
        left = bool(np.any((final[i] < low) | (final[i] > high)))
        terminated = np.zeros(length, dtype=bool)
        terminated[-1] = reached or left
        episodes.append(
            EpisodeBuffer(
                id=i,
                observations=observations,
                actions=dataset.actions[start : start + length].astype(np.float64),
                rewards=list(reward_at[1:]),  # the reward after a step is the reward at the state it reaches
                terminations=list(terminated),
                truncations=list(~terminated & (np.arange(length) == length - 1)),
                infos={
                    "held_out": np.full(length + 1, bool(dataset.test[i])),
                    "reward_at_state": reward_at,
                    "cost": np.zeros(length + 1),  # no obstacles to touch (SCENARIO)
                },
            )
        )
    recipe = str(envs.Exploration(**exploration_record(dataset.metadata)))
    folder = datasets_folder() / dataset_id
    replaced = folder.with_name(f".{folder.name}.replaced")  # Minari lists no hidden folder
    shutil.rmtree(replaced, ignore_errors=True)
    if folder.exists():
        os.replace(folder, replaced)
    try:
        created = minari.create_dataset_from_buffers(
            dataset_id,
            episodes,
            env=envs.gym_id(robot, SCENARIO),
            eval_env=envs.gym_id(robot, "dynamic"),  # where the benchmark evaluates planners
            algorithm_name=f"{recipe} random actions (safediff collect)",
            author="safediff",
            code_permalink="https://pypi.org/project/safediff/",
            description=f"{robot.name}: {dataset.trajectories} trajectories of random actions ({recipe}) without "
            "obstacles, from `safediff collect`; infos['held_out'] marks the held-out split, infos['cost'] is the "
            "safe-RL cost of each step (zero: no obstacles).",
            requirements=["safediff"],
        )
        created.storage.update_metadata({METADATA_KEY: json.dumps(dataset.metadata)})
    except BaseException:  # Ctrl-C included: no half-written dataset, and the replaced one back
        shutil.rmtree(folder, ignore_errors=True)
        if replaced.exists():
            os.replace(replaced, folder)
        raise
    shutil.rmtree(replaced, ignore_errors=True)
    return dataset_id


def load(dataset_id: str) -> Dataset:
    """Our dataset from the Minari dataset `dataset_id` (one made by `export`)."""
    minari = require_minari()
    if dataset_id not in minari.list_local_datasets():
        raise ValueError(
            f"no Minari dataset {dataset_id!r} here (found {sorted(minari.list_local_datasets()) or 'none'}; "
            f"{DATASETS_VARIABLE} sets where they are looked for); make one with `safediff export-minari`"
        )
    minari_dataset = minari.load_dataset(dataset_id)
    metadata = minari_dataset.storage.metadata.get(METADATA_KEY)
    if metadata is None:
        raise ValueError(f"Minari dataset {dataset_id!r} was not made by safediff (its metadata lack {METADATA_KEY})")
    metadata = json.loads(metadata)
    robot = envs.robot_spec(metadata["robot"])
    state_dim = robot.state_dim
    states, actions, rewards, goals, lengths, test = [], [], [], [], [], []
    for episode in minari_dataset.iterate_episodes():
        states.append(episode.observations[:-1, :state_dim].astype(np.float32))
        actions.append(episode.actions.astype(np.float32))
        goals.append(episode.observations[0, state_dim : state_dim + 2].astype(np.float32))
        rewards.append(episode.infos["reward_at_state"][:-1].astype(np.float32))
        lengths.append(len(episode.actions))
        test.append(bool(episode.infos["held_out"][0]))
    states_out, lengths_out, goals_out = np.concatenate(states), np.array(lengths, dtype=np.int64), np.array(goals)
    arrays = {
        "states": states_out,
        "actions": np.concatenate(actions),
        "rewards": np.concatenate(rewards),
        "goals": goals_out,
        "starts": np.concatenate([[0], np.cumsum(lengths_out)[:-1]]).astype(np.int64),
        "lengths": lengths_out,
        "test": np.array(test),
    }
    digest = hashlib.sha256()
    for values in arrays.values():
        digest.update(np.ascontiguousarray(values).tobytes())
    dataset = Dataset(
        robot=robot.name,
        metadata=metadata,
        fingerprint=digest.hexdigest()[:16],
        source=f"minari:{dataset_id}",
        **arrays,
    )
    problem = dataset.problem()
    if problem:
        raise ValueError(f"Minari dataset {dataset_id!r} is damaged: {problem}")
    return dataset
