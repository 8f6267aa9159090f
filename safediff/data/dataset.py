"""Offline data from random actions (paper section VI-B), and windows of it for training.

Collection steps many trajectories at once with `mujoco.rollout` on several threads, on the
benchmark's own robot model, so the data follow the environments' dynamics exactly. Every
trajectory starts from the data-collection state distribution (uniform over the state set,
any attitude) with a uniform goal, is driven by the robot's action noise (`envs.exploration`: the
paper's uniform actions for the paper's robots), and ends when it comes within the goal radius or leaves
the state set; it is kept if it holds at least one horizon of steps. Each stored row is
(s_t, a_t, r_t) with r_t = -|p_t - g|^2; the state that ended a trajectory is not stored.
"""

from __future__ import annotations

import ast
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs import ObstaclePool, RobotSpec, StateMap  # first: envs chooses MuJoCo's OpenGL backend
import mujoco
from mujoco import rollout
from envs import exploration as noise
from envs.files import write_atomically
from envs.scene import build_model
from safediff.config import DataConfig

COLLECTOR_VERSION = 1
_ARRAYS = ("states", "actions", "rewards", "goals", "starts", "lengths", "test")


@dataclass(frozen=True, eq=False)
class Dataset:
    """Trajectories as flat arrays: rows `starts[i] : starts[i] + lengths[i]` are trajectory i."""

    robot: str
    states: np.ndarray  # (rows, state_dim) float32
    actions: np.ndarray  # (rows, action_dim) float32, the actions applied
    rewards: np.ndarray  # (rows,) float32
    goals: np.ndarray  # (trajectories, 2) float32
    starts: np.ndarray  # (trajectories,) int64
    lengths: np.ndarray  # (trajectories,) int64
    test: np.ndarray  # (trajectories,) bool, held out
    metadata: dict
    fingerprint: str = ""
    source: str = ""  # the file it was read from

    @property
    def trajectories(self) -> int:
        return len(self.starts)

    def save(self, path: str | Path) -> Path:
        """Write atomically (`write_atomically`), so no half-written file remains."""

        def write(partial: Path) -> None:
            with open(partial, "wb") as file:
                np.savez(
                    file, **{name: getattr(self, name) for name in _ARRAYS}, metadata=np.array(repr(self.metadata))
                )

        return write_atomically(path, write)

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read and check a dataset file; a damaged or foreign file is refused with what is wrong."""
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"dataset {path} is a folder; give the .npz file")
        if not path.is_file():
            raise FileNotFoundError(f"dataset {path} does not exist; make one with `safediff collect`")
        try:
            with np.load(path, allow_pickle=False) as file:
                missing = [name for name in (*_ARRAYS, "metadata") if name not in file.files]
                arrays = {name: file[name] for name in _ARRAYS if name in file.files}
                metadata = _literal(str(file["metadata"])) if "metadata" in file.files else {}
        except Exception as error:  # numpy, zipfile and zlib raise many kinds for a damaged file
            raise ValueError(
                f"dataset {path} cannot be read: it is not a safediff dataset (.npz), or it is truncated or corrupted "
                f"({type(error).__name__}: {error})"
            ) from None
        if missing:
            raise ValueError(f"dataset {path} is not a safediff dataset: it lacks {missing}")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        dataset = cls(robot=str(metadata["robot"]), metadata=metadata, fingerprint=digest, source=str(path), **arrays)
        problem = dataset.problem()
        if problem:
            raise ValueError(f"dataset {path} is damaged: {problem}")
        return dataset

    def problem(self) -> str | None:
        """What makes the arrays inconsistent or unusable, or None."""
        rows, count = len(self.states), len(self.starts)
        shapes = {
            "states": (self.states.ndim == 2, "(rows, state_dim)"),
            "actions": (self.actions.ndim == 2, "(rows, action_dim)"),
            "rewards": (self.rewards.ndim == 1, "(rows,)"),
            "goals": (self.goals.ndim == 2 and self.goals.shape[-1] == 2, "(trajectories, 2)"),
            "starts": (self.starts.ndim == 1, "(trajectories,)"),
            "lengths": (self.lengths.ndim == 1, "(trajectories,)"),
            "test": (self.test.ndim == 1, "(trajectories,)"),
        }
        for name, (right, shape) in shapes.items():
            if not right:
                return f"{name} has shape {getattr(self, name).shape}, expected {shape}"
        for name in ("actions", "rewards"):
            if len(getattr(self, name)) != rows:
                return f"{name} has {len(getattr(self, name))} rows but states have {rows}"
        for name in ("goals", "lengths", "test"):
            if len(getattr(self, name)) != count:
                return f"{name} has {len(getattr(self, name))} entries but starts have {count} (one per trajectory)"
        if count == 0:
            return "it holds no trajectories"
        if (
            np.any(self.lengths < 1)
            or self.lengths.sum() != rows
            or not np.array_equal(self.starts, np.concatenate([[0], np.cumsum(self.lengths)[:-1]]))
        ):
            return (
                f"starts and lengths do not tile the {rows} rows "
                "(trajectory i must be rows starts[i] : starts[i] + lengths[i], back to back)"
            )
        for name in ("states", "actions", "rewards", "goals"):
            values = getattr(self, name)
            if not np.issubdtype(values.dtype, np.number) or not np.all(np.isfinite(values)):
                return f"{name} holds non-finite values (NaN or infinity) or is not numeric"
        return None

    def check(self, robot: RobotSpec) -> None:
        """Refuse a dataset of another robot, or one whose rows do not fit the robot's spec."""
        name = f"dataset {self.source}" if self.source else "dataset"
        if self.robot != robot.name:
            raise ValueError(f"{name} is for robot {self.robot!r}, not {robot.name!r}")
        if self.states.shape[1] != robot.state_dim or self.actions.shape[1] != robot.action_dim:
            raise ValueError(
                f"{name} has states of {self.states.shape[1]} and actions of {self.actions.shape[1]} entries; "
                f"{robot.name} has {robot.state_dim} and {robot.action_dim}"
            )

    def windows(self, horizon: int, test: bool) -> np.ndarray:
        """First rows of every window of `horizon` rows inside one trajectory of the split."""
        keep = (self.test == test) & (self.lengths >= horizon)
        starts, counts = self.starts[keep], self.lengths[keep] - horizon + 1
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        return np.repeat(starts, counts) + offsets


def _noise_record(exploration: noise.Exploration, action_set) -> dict:
    return {
        "exploration": exploration.describe(),
        "sampled_action_bounds": [b.tolist() for b in action_set.bounding_box],
    }


def exploration_record(metadata: dict) -> dict:
    """A dataset's action noise as its metadata hold it; the paper's where they name none."""
    return metadata.get("exploration", noise.PAPERS.describe())


def _literal(text: str) -> dict:
    value = ast.literal_eval(text)
    if not isinstance(value, dict) or "robot" not in value:
        raise ValueError("metadata is missing")
    return value


def _simulation(robot: RobotSpec) -> tuple:
    """The robot's model without obstacles, its state map, control substeps, a full physics state
    (mjSTATE_FULLPHYSICS) to start from, and where qpos and qvel lie in it."""
    model = build_model(robot, ObstaclePool(0, 0))
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    template = mujoco.MjData(model)
    mujoco.mj_forward(model, template)
    physics_state = np.empty(mujoco.mj_stateSize(model, full))
    mujoco.mj_getState(model, template, physics_state, full)
    qpos_at, qvel_at = slice(1, 1 + model.nq), slice(1 + model.nq, 1 + model.nq + model.nv)
    substeps = round(robot.control_timestep / model.opt.timestep)
    return model, StateMap(robot, model), substeps, physics_state, qpos_at, qvel_at


def next_states(robot: RobotSpec, states: np.ndarray, actions: np.ndarray, threads: int = 2) -> np.ndarray:
    """The state one control step after each (state, action) row, simulated on the benchmark's model
    (as the collector does), all rows at once."""
    model, state_map, substeps, physics_state, qpos_at, qvel_at = _simulation(robot)
    physics = np.tile(physics_state, (len(states), 1))
    qpos, qvel = physics[:, qpos_at], physics[:, qvel_at]
    state_map.write(np.asarray(states, dtype=np.float64), qpos, qvel)
    physics[:, qpos_at], physics[:, qvel_at] = qpos, qvel
    controls = np.repeat(np.asarray(actions, dtype=np.float64)[:, None], substeps, axis=1)
    trajectory, _ = rollout.rollout(model, [mujoco.MjData(model) for _ in range(threads)], physics, controls)
    return state_map.state(trajectory[:, -1, qpos_at], trajectory[:, -1, qvel_at])


def exploration_of(robot: RobotSpec, config: DataConfig) -> noise.Exploration:
    """The recipe: the configuration's, else the robot's, else the one that covers robots best."""
    return config.exploration or robot.exploration or noise.DEFAULT


def collect(robot: RobotSpec, config: DataConfig, horizon: int, seed: int = 0, progress: bool = True) -> Dataset:
    """Simulate `config.trajectories` kept trajectories of random actions (`exploration_of`)."""
    if config.trajectories < 2:
        raise ValueError(f"need at least 2 trajectories (one to hold out), got {config.trajectories}")
    model, state_map, substeps, physics_state, qpos_at, qvel_at = _simulation(robot)
    random = np.random.RandomState(seed)
    n = config.parallel
    exploration = exploration_of(robot, config)
    action_set = (
        robot.actions if exploration.controls == "all" else noise.restricted(robot.actions, *noise.acting_range(model))
    )
    draws = exploration.noise(action_set, n, config.max_length, random)
    goal_radius = config.goal_radius * robot.length_scale  # written for the paper's arena
    low, high = robot.state_bounds
    position = list(robot.position_indices)
    buffer_states = np.zeros((n, config.max_length, robot.state_dim))
    buffer_actions = np.zeros((n, config.max_length, robot.action_dim))
    lengths = np.zeros(n, dtype=np.int64)
    physics = np.tile(physics_state, (n, 1))
    goals = np.zeros((n, 2))

    def restart(slots: np.ndarray) -> None:
        states = np.array([robot.random_state(random) for _ in slots]).reshape(len(slots), robot.state_dim)
        physics[slots] = physics_state  # time 0, and what the state leaves out (a car's wheels) at the reference
        qpos, qvel = physics[slots, qpos_at], physics[slots, qvel_at]
        state_map.write(states, qpos, qvel)
        physics[slots, qpos_at], physics[slots, qvel_at] = qpos, qvel
        goals[slots] = random.uniform(-robot.arena, robot.arena, size=(len(slots), 2))
        lengths[slots] = 0
        draws.restart(slots)

    restart(np.arange(n))
    kept_states, kept_actions, kept_goals = [], [], []
    simulated = 0  # control steps simulated, the discarded short trajectories included
    datas = [mujoco.MjData(model) for _ in range(config.threads)]
    with tqdm(total=config.trajectories, desc=f"collect {robot.name}", unit="traj", disable=not progress) as bar:
        while len(kept_states) < config.trajectories:
            states = state_map.state(physics[:, qpos_at], physics[:, qvel_at])
            actions = draws.draw().astype(np.float32).astype(np.float64)
            rows = np.arange(n)
            buffer_states[rows, lengths] = states
            buffer_actions[rows, lengths] = actions
            lengths += 1
            controls = np.repeat(actions[:, None], substeps, axis=1)
            trajectory, _ = rollout.rollout(model, datas, physics, controls, persistent_pool=True)
            simulated += n
            physics = trajectory[:, -1]
            after = state_map.state(physics[:, qpos_at], physics[:, qvel_at])
            reached = np.linalg.norm(after[:, position] - goals, axis=1) <= goal_radius
            left = np.any((after < low) | (after > high), axis=1)
            done = np.flatnonzero(reached | left | (lengths >= config.max_length))
            for slot in done:
                if lengths[slot] >= horizon and len(kept_states) < config.trajectories:
                    kept_states.append(buffer_states[slot, : lengths[slot]].copy())
                    kept_actions.append(buffer_actions[slot, : lengths[slot]].copy())
                    kept_goals.append(goals[slot].copy())
                    bar.update()
            if len(done):
                restart(done)

    lengths_out = np.array([len(s) for s in kept_states], dtype=np.int64)
    states_out = np.concatenate(kept_states)
    goals_out = np.array(kept_goals)
    rewards = -np.sum((states_out[:, position] - np.repeat(goals_out, lengths_out, axis=0)) ** 2, axis=1)
    test = np.zeros(len(kept_states), dtype=bool)
    test[random.permutation(len(kept_states))[: max(1, round(config.test_fraction * len(kept_states)))]] = True
    metadata = {
        "robot": robot.name,
        "control_timestep": robot.control_timestep,
        "state_names": list(robot.state_names),
        "state_bounds": [b.tolist() for b in robot.state_bounds],
        "action_bounds": [b.tolist() for b in robot.action_bounds],
        "horizon": horizon,
        "goal_radius": goal_radius,
        "max_length": config.max_length,
        "seed": seed,
        "simulated_control_steps": simulated,
        "substeps": substeps,
        "collector_version": COLLECTOR_VERSION,
        "mujoco_version": mujoco.__version__,
        # the action noise where it is not the paper's (uniform over the whole action set), which
        # datasets without this entry hold
        **(
            {}
            if exploration.recipe == "uniform" and action_set is robot.actions
            else _noise_record(exploration, action_set)
        ),
    }
    return Dataset(
        robot=robot.name,
        states=states_out.astype(np.float32),
        actions=np.concatenate(kept_actions).astype(np.float32),
        rewards=rewards.astype(np.float32),
        goals=goals_out.astype(np.float32),
        starts=np.concatenate([[0], np.cumsum(lengths_out)[:-1]]).astype(np.int64),
        lengths=lengths_out,
        test=test,
        metadata=metadata,
    )
