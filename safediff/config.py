"""Typed configuration and its presets: `smoke` (seconds, for tests and CI), `cpu` (what the
committed checkpoints were trained with, on 2 CPU cores) and `paper` (the paper's sizes and
Table II; a GPU run)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from envs import Exploration, RobotSpec

PAPER_ROBOTS = ("point_mass", "quadrotor2d")  # the robots the paper evaluates, whose models ship in the package
TRAJECTORY_KINDS = ("states", "states-actions")  # the paper's "w/ ID" and "w/o ID"
MODEL_KINDS = ("diffusion", "value", "inverse-dynamics", "dynamics", "distilled")
TRAJECTORY_MODELS = ("diffusion", "distilled")  # the model kinds of a trajectory kind, which names their files
PREDICTIONS = ("epsilon", "x0")


@dataclass(frozen=True)
class DataConfig:
    """Offline data from random actions (paper section VI-B)."""

    trajectories: int  # kept trajectories, train and test together
    # the action noise (`envs.exploration`); None: the robot's (`RobotSpec.exploration`), the paper's
    # uniform actions for the paper's robots
    exploration: Exploration | None = None
    # a trajectory ends when it comes this close to its goal (paper VI-B), in the paper's arena: scaled
    # with the robot's (`RobotSpec.length_scale`)
    goal_radius: float = 0.2
    test_fraction: float = 0.1  # share of trajectories held out, split by trajectory
    max_length: int = 200  # control steps; longer random walks are cut here
    parallel: int = 1024  # trajectories simulated at once
    threads: int = 2  # MuJoCo rollout threads


@dataclass(frozen=True)
class UNetConfig:
    """Temporal U-Net of Diffuser: residual blocks of two temporal convolutions, group norm, Mish."""

    width: int = 32
    multipliers: tuple[int, ...] = (1, 2, 4, 8)
    kernel: int = 5
    groups: int = 8


@dataclass(frozen=True)
class ValueConfig:
    """The U-Net's encoder, then fully connected layers to one number."""

    encoder: UNetConfig = field(default_factory=UNetConfig)
    hidden: int = 256


@dataclass(frozen=True)
class InverseDynamicsConfig:
    hidden: tuple[int, ...] = (512, 512)  # paper VI-B


@dataclass(frozen=True)
class DynamicsConfig:
    """The forward model s_t+1 = s_t + f(s_t, a_t), learned from the same offline data; the
    `feasible` method rolls plans out through it, one call per plan step, so it is kept small."""

    hidden: tuple[int, ...] = (256, 256)


@dataclass(frozen=True)
class DiffusionConfig:
    steps: int = 20  # K, paper Table II
    prediction: str = (
        "epsilon"  # what the network predicts: "epsilon" (measured to plan better) or "x0" (the reference)
    )
    clip_denoised: bool = True  # clip predicted x0 to the normalised range [-1, 1]


@dataclass(frozen=True)
class TrainConfig:
    steps: int
    batch: int
    learning_rate: float
    ema_decay: float = 0.995
    ema_every: int = 10
    eval_every: int = 500
    eval_windows: int = 2048  # held-out windows scored at every evaluation
    grad_accumulation: int = 1
    seed: int = 0


@dataclass(frozen=True)
class Preset:
    name: str
    data: DataConfig
    horizon_scale: float  # the planning horizon is the robot's (RobotSpec.horizon) times this
    unet: UNetConfig
    value: ValueConfig
    inverse_dynamics: InverseDynamicsConfig
    diffusion: DiffusionConfig
    training: dict[str, TrainConfig]  # per model kind
    dynamics: DynamicsConfig = DynamicsConfig()

    def horizon(self, robot: RobotSpec) -> int:
        """The robot's planning horizon scaled by the preset, in control steps (at least 2)."""
        return max(2, round(robot.horizon * self.horizon_scale))

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        data=DataConfig(trajectories=300, parallel=128),
        horizon_scale=0.4,
        unet=UNetConfig(width=8, multipliers=(1, 2)),
        value=ValueConfig(UNetConfig(width=8, multipliers=(1, 2)), hidden=32),
        inverse_dynamics=InverseDynamicsConfig(hidden=(64, 64)),
        diffusion=DiffusionConfig(),
        training={
            kind: TrainConfig(steps=60, batch=32, learning_rate=2e-3, ema_every=1, eval_every=20, eval_windows=128)
            for kind in MODEL_KINDS
        },
        dynamics=DynamicsConfig(hidden=(64, 64)),
    ),
    "cpu": Preset(
        name="cpu",
        data=DataConfig(trajectories=20_000),
        horizon_scale=1.0,
        unet=UNetConfig(width=16, multipliers=(1, 2, 4)),
        value=ValueConfig(UNetConfig(width=16, multipliers=(1, 2, 4)), hidden=128),
        inverse_dynamics=InverseDynamicsConfig(),
        diffusion=DiffusionConfig(),
        training={
            "diffusion": TrainConfig(steps=10_000, batch=128, learning_rate=5e-4, eval_every=500),
            "value": TrainConfig(steps=8_000, batch=128, learning_rate=5e-4, eval_every=500),
            "inverse-dynamics": TrainConfig(steps=5_000, batch=256, learning_rate=1e-3, eval_every=500),
            "dynamics": TrainConfig(steps=5_000, batch=256, learning_rate=1e-3, eval_every=500),
            # fine-tuned from the diffusion model, against its guided sampler's plans (docs/speed.md)
            "distilled": TrainConfig(steps=4_000, batch=128, learning_rate=2e-4, eval_every=250),
        },
    ),
    "paper": Preset(
        name="paper",
        data=DataConfig(trajectories=100_000),
        horizon_scale=1.0,
        unet=UNetConfig(),
        value=ValueConfig(),
        inverse_dynamics=InverseDynamicsConfig(),
        diffusion=DiffusionConfig(),
        training={
            kind: TrainConfig(steps=1_000_000, batch=32, learning_rate=2e-5, grad_accumulation=2, eval_every=10_000)
            for kind in MODEL_KINDS
        },
    ),
}


def preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid presets: {sorted(PRESETS)}")
    return PRESETS[name]
