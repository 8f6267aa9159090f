"""Checkpoints that describe themselves, written atomically, and rebuilt into their networks.

A checkpoint holds the EMA weights and everything needed to use them: model kind,
configuration, robot, horizon, trajectory kind, normaliser, training step, held-out loss and
the fingerprint of the dataset it was trained on. `load` checks it against what the caller
expects and says what does not match.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from torch import nn

import envs
from envs.files import write_atomically
from safediff.config import (
    TRAJECTORY_MODELS,
    MODEL_KINDS,
    TRAJECTORY_KINDS,
    DiffusionConfig,
    DynamicsConfig,
    InverseDynamicsConfig,
    UNetConfig,
    ValueConfig,
)
from safediff.devices import torch_device
from safediff.paths import train_command
from safediff.models.normaliser import Normaliser
from safediff.models.networks import ForwardDynamics, GoalConditionedUNet, InverseDynamics, TemporalUNet, ValueNetwork

FORMAT = "safediff-checkpoint/1"


def checkpoint_name(kind: str, trajectory: str | None = None) -> str:
    """File stem of a model: diffusion-states, diffusion-states-actions, distilled-states, value, ..."""
    return f"{kind}-{trajectory}" if kind in TRAJECTORY_MODELS else kind


def channels(robot: envs.RobotSpec, trajectory: str) -> int:
    return robot.state_dim + (robot.action_dim if trajectory == "states-actions" else 0)


def build_network(kind: str, robot: envs.RobotSpec, horizon: int, trajectory: str | None, config: dict) -> nn.Module:
    if kind == "diffusion":
        return TemporalUNet(channels(robot, trajectory), UNetConfig(**_tuples(config["unet"])))
    if kind == "distilled":
        return GoalConditionedUNet(channels(robot, trajectory), UNetConfig(**_tuples(config["unet"])))
    if kind == "value":
        value = config["value"]
        return ValueNetwork(
            robot.state_dim, horizon, ValueConfig(UNetConfig(**_tuples(value["encoder"])), value["hidden"])
        )
    if kind == "inverse-dynamics":
        return InverseDynamics(
            robot.state_dim, robot.action_dim, InverseDynamicsConfig(tuple(config["inverse_dynamics"]["hidden"]))
        )
    if kind == "dynamics":
        return ForwardDynamics(robot.state_dim, robot.action_dim, DynamicsConfig(tuple(config["dynamics"]["hidden"])))
    raise ValueError(f"unknown model kind {kind!r}; valid kinds: {list(MODEL_KINDS)}")


def _tuples(entry: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in entry.items()}


@dataclass
class Checkpoint:
    kind: str
    robot: str
    horizon: int
    trajectory: str | None  # the trajectory kind of a diffusion model; None otherwise
    config: dict  # the preset's model configuration (unet, value, inverse_dynamics, diffusion, training)
    normaliser: Normaliser
    step: int
    held_out_loss: float
    dataset: str  # fingerprint of the training data
    weights: dict  # EMA state dict
    extra: dict  # kind-specific numbers, e.g. the value model's target scale
    # How it was trained: world_size (processes, torchrun), batch_per_process, and `processes`,
    # the world size from each step on; empty in checkpoints older than the record (one process).
    training: dict = field(default_factory=dict)

    def network(self, device: torch.device | str = "cpu") -> nn.Module:
        """The network with its weights, in evaluation mode, on `device`."""
        net = build_network(self.kind, envs.robot_spec(self.robot), self.horizon, self.trajectory, self.config)
        net.load_state_dict(self.weights)
        return net.to(device).eval()

    @property
    def diffusion(self) -> DiffusionConfig:
        return DiffusionConfig(**self.config["diffusion"])

    def to_dict(self) -> dict:
        entry = {k: v for k, v in self.__dict__.items() if k != "normaliser"}
        return {"format": FORMAT, **entry, "normaliser": self.normaliser.to_dict()}

    def save(self, path: str | Path) -> Path:
        return atomic_save(self.to_dict(), path)

    @classmethod
    def load(
        cls,
        path: str | Path,
        kind: str | None = None,
        robot: str | None = None,
        horizon: int | None = None,
        trajectory: str | None = None,
    ) -> Checkpoint:
        path = Path(path)
        entry = read(path)
        if entry.get("format") != FORMAT:
            raise ValueError(f"checkpoint {path} has format {entry.get('format')!r}, expected {FORMAT!r}")
        entry.pop("format")
        try:
            checkpoint = cls(**{**entry, "normaliser": Normaliser.from_dict(entry["normaliser"])})
        except (TypeError, KeyError) as error:
            raise ValueError(f"checkpoint {path} is missing fields: {error}") from None
        expected = {"kind": kind, "robot": robot, "horizon": horizon, "trajectory": trajectory}
        wrong = [
            f"{name} is {getattr(checkpoint, name)!r}, not {value!r}"
            for name, value in expected.items()
            if value is not None and getattr(checkpoint, name) != value
        ]
        if wrong:
            raise ValueError(f"checkpoint {path} does not fit: {'; '.join(wrong)}")
        if trajectory is not None and trajectory not in TRAJECTORY_KINDS:
            raise ValueError(f"unknown trajectory kind {trajectory!r}; valid kinds: {list(TRAJECTORY_KINDS)}")
        return checkpoint


def read(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        entry = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a damaged file
        raise ValueError(f"checkpoint {path} cannot be read (damaged or not a checkpoint): {error}") from None
    if not isinstance(entry, dict):
        raise ValueError(f"checkpoint {path} is not a safediff checkpoint")
    return entry


def atomic_save(entry: dict, path: str | Path) -> Path:
    """torch.save to a temporary file, then rename: a crash never leaves half a checkpoint."""
    return write_atomically(path, lambda partial: torch.save(entry, partial))


@dataclass
class Models:
    """The networks a planner needs, loaded and checked together from one checkpoint folder."""

    robot: envs.RobotSpec
    trajectory: str
    diffusion: Checkpoint | None  # None only in `Models.none`, for methods that read no model
    value: Checkpoint | None
    inverse_dynamics: Checkpoint | None
    diffusion_path: Path | None
    dynamics: Checkpoint | None = None  # the forward model, for methods that roll plans out
    # The guided sampler distilled into one pass (`safediff train distilled`), where the folder has one.
    distilled: Checkpoint | None = None
    # Where the planners build the networks and plan; the checkpoints' weights stay on the CPU as read.
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @classmethod
    def load(cls, folder: str | Path, robot: str, trajectory: str = "states", dynamics: bool = False) -> Models:
        """The models of one trajectory kind; `dynamics` also loads the forward model (`safediff train dynamics`)."""
        if trajectory not in TRAJECTORY_KINDS:
            raise ValueError(f"unknown trajectory kind {trajectory!r}; valid kinds: {list(TRAJECTORY_KINDS)}")
        folder = Path(folder)
        path = {kind: folder / f"{checkpoint_name(kind, trajectory)}.pt" for kind in MODEL_KINDS}
        needed = ["diffusion", "value", *(["inverse-dynamics"] if trajectory == "states" else [])]
        missing = [kind for kind in needed + (["dynamics"] if dynamics else []) if not path[kind].is_file()]
        if missing:
            commands = "; ".join(f"`{train_command(kind, robot, folder, trajectory)}`" for kind in missing)
            names = ", ".join(path[kind].name for kind in missing)
            raise FileNotFoundError(f"the checkpoint folder {folder} has no {names}; train them with {commands}")
        diffusion_path = path["diffusion"]
        diffusion = Checkpoint.load(diffusion_path, kind="diffusion", robot=robot, trajectory=trajectory)
        value = Checkpoint.load(path["value"], kind="value", robot=robot, horizon=diffusion.horizon)
        inverse = (
            Checkpoint.load(path["inverse-dynamics"], kind="inverse-dynamics", robot=robot)
            if trajectory == "states"
            else None
        )
        forward = Checkpoint.load(path["dynamics"], kind="dynamics", robot=robot) if dynamics else None
        distilled = (
            Checkpoint.load(
                path["distilled"], kind="distilled", robot=robot, horizon=diffusion.horizon, trajectory=trajectory
            )
            if path["distilled"].is_file()
            else None
        )
        return cls(envs.robot_spec(robot), trajectory, diffusion, value, inverse, diffusion_path, forward, distilled)

    def to(self, device: torch.device | str) -> Models:
        """The same models, planned with on `device` (`safediff.devices.torch_device` checks it)."""
        return replace(self, device=torch_device(device))

    @classmethod
    def none(cls, robot: str) -> Models:
        """No models at all: what a method that reads none (`Method.needs` empty, such as a planner from
        outside the package) is evaluated with where the robot has no checkpoints."""
        return cls(envs.robot_spec(robot), "states", None, None, None, None)

    @functools.cached_property
    def fingerprint(self) -> str:
        """Identifies the weights, so results can say which models made them."""
        return self.fingerprint_of("diffusion", "value", "inverse_dynamics", "dynamics")

    def of_kind(self, kind: str) -> Checkpoint | None:
        """The loaded model of `kind`, as `safediff train` names it ("inverse-dynamics": `inverse_dynamics`)."""
        return getattr(self, kind.replace("-", "_"))

    def fingerprint_of(self, *models: str) -> str:
        """Identifies the weights of the named models (attribute names), those loaded."""
        digest = hashlib.sha256()
        for checkpoint in (getattr(self, name) for name in models):
            if checkpoint is not None:
                for name, tensor in sorted(checkpoint.weights.items()):
                    digest.update(name.encode())
                    digest.update(tensor.detach().cpu().numpy().tobytes())
        return digest.hexdigest()[:16]

    @property
    def horizon(self) -> int:
        return self.diffusion.horizon
