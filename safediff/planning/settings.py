"""The settings of the planner's sampler and of each method's own stages (`PlannerConfig` holds them
all), and the checks every settings dataclass makes, with one wording: a setting is named as records
and the command line name it. Settings only, no torch: the command line's --help reads them."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from envs import RobotSpec

SAMPLERS = ("ddpm", "ddim", "distilled")
# the cores this process may run on: the oracle's rollouts use them all by default
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
DDIM_GUIDES = ("mean", "input")


def as_floats(settings: object, *names: str) -> None:
    """Store these settings of a frozen dataclass as floats: s = 100 and s = 100.0 are one
    setting, in results files too."""
    for name in names:
        object.__setattr__(settings, name, float(getattr(settings, name)))


def check_limits(limits: dict[str, tuple[int, int, int]]) -> None:
    """`limits`: name -> (value, low, high), each refused outside [low, high]."""
    for name, (value, low, high) in limits.items():
        if not (low <= value <= high):
            raise ValueError(f"{name} must be in [{low}, {high}], got {value}")


def check_numbers(numbers: dict[str, tuple[float, bool, str]]) -> None:
    """`numbers`: name -> (value, whether it keeps its rule, the rule), each refused unless finite and kept."""
    for name, (value, holds, rule) in numbers.items():
        if not (np.isfinite(value) and holds):
            raise ValueError(f"{name} must be a finite number {rule}, got {value}")


@dataclass(frozen=True)
class SamplerSettings:
    """How the plans are denoised. `sampler` None is the method's own (`Method.sampler`): for `feasible`
    its distilled model where there is one, else DDIM; the paper's DDPM for the others. The `ddim_`
    settings are read under DDIM and the distilled sampler only."""

    sampler: str | None = field(
        default=None,
        metadata={
            "help": "ddpm, the paper's: one network pass per noise level, warm_start of them after the first "
            "control step; ddim: jumps between levels, ddim_steps passes; distilled: after the first control "
            "step, one pass of the distilled model (distilled-states.pt, `safediff train distilled`) and no "
            "guidance, the first step as ddim; default: the method's (for feasible its distilled model where "
            "there is one, else ddim; ddpm for the others)",
            "choices": SAMPLERS,
        },
    )
    # the defaults: docs/speed.md, "Samplers" (development seeds)
    ddim_steps: int = field(default=2, metadata={"help": "ddim: network passes of a warm-started control step"})
    ddim_level: int = field(
        default=3, metadata={"help": "ddim: the noise level (0 the least noisy) a warm start re-noises the plans to"}
    )
    ddim_cold_steps: int = field(default=5, metadata={"help": "ddim: network passes of an episode's first step"})
    ddim_eta: float = field(
        default=0.0, metadata={"help": "ddim: the share of DDPM's noise each jump adds, 0 (none) to 1 (DDPM's)"}
    )
    ddim_unguided_last: int = field(
        default=1, metadata={"help": "ddim: passes at the end of a control step that run without guidance"}
    )

    ddim_guide: str = field(
        default="mean",
        metadata={
            "help": "ddim: what the value gradient moves, mean: the pass's denoised plans (as DDPM); input: its "
            "noisy plans, before the U-Net denoises them",
            "choices": DDIM_GUIDES,
        },
    )

    def __post_init__(self) -> None:
        as_floats(self, "ddim_eta")

    def check(self, diffusion_steps: int) -> None:
        if self.sampler is not None and self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; valid samplers: {list(SAMPLERS)}")
        if self.ddim_guide not in DDIM_GUIDES:
            raise ValueError(f"unknown ddim_guide {self.ddim_guide!r}; valid: {list(DDIM_GUIDES)}")
        check_limits(
            {
                "ddim_level": (self.ddim_level, 0, diffusion_steps - 1),
                "ddim_steps": (self.ddim_steps, 1, self.ddim_level + 1),
                "ddim_cold_steps": (self.ddim_cold_steps, 1, diffusion_steps),
                "ddim_unguided_last": (self.ddim_unguided_last, 0, diffusion_steps),
            }
        )
        check_numbers({"ddim_eta": (self.ddim_eta, 0 <= self.ddim_eta <= 1, "in [0, 1]")})


@dataclass(frozen=True)
class FeasibleSettings:
    """The `feasible` method's own settings."""

    feasible_levels: int = field(
        default=1, metadata={"help": "make the plans feasible in the last this many denoising levels"}
    )
    evade_steps: int = field(
        default=5, metadata={"help": "steps of an evasive manoeuvre before it returns to the action set's centre"}
    )
    # more alternate with the projection, and plan worse (docs/lab-notes.md)
    feasible_passes: int = field(default=1, metadata={"help": "rollouts per denoising level"})
    escape_samples: int = field(
        default=0,
        metadata={
            "help": "where no plan is safe, random action sequences (a new action every evade_steps steps) rolled "
            "out besides the sixteen manoeuvres; of those that stay safe longest, the one that ends nearest the "
            "goal (the waypoint, aimed at one); 0: the sixteen alone, the first that stays safe longest"
        },
    )

    contact_fallback: bool = field(
        default=False,
        metadata={
            "help": "where no plan is safe, rank the plans and escapes by how long they stay out of contact (the "
            "bare obstacles, the arena), then by how long they stay safe: the oracle's order; off: safe steps alone"
        },
    )

    def check(self, diffusion_steps: int) -> None:
        check_limits(
            {
                "feasible_levels": (self.feasible_levels, 1, diffusion_steps),
                "feasible_passes": (self.feasible_passes, 1, 100),
                "evade_steps": (self.evade_steps, 0, 1000),
                "escape_samples": (self.escape_samples, 0, 65536),
            }
        )


@dataclass(frozen=True)
class BarrierSettings:
    """The `cbf` method's own settings."""

    barrier_rate: float = field(
        default=1.0,
        metadata={"help": "gamma of the barrier condition h(x') >= (1 - gamma) h(x) at each denoising update"},
    )

    def __post_init__(self) -> None:
        as_floats(self, "barrier_rate")

    def check(self) -> None:
        check_numbers({"barrier_rate": (self.barrier_rate, 0 < self.barrier_rate <= 1, "in (0, 1]")})


@dataclass(frozen=True)
class MPCSettings:
    """The MPPI update's settings (`mppi` and `oracle`); `samples` is `mppi`'s (the oracle's are its own)."""

    samples: int = field(default=256, metadata={"help": "action sequences sampled per episode and MPC iteration"})
    mpc_iterations: int = field(
        default=1, metadata={"help": "MPPI updates per control step (the first step of an episode: 4 times as many)"}
    )
    temperature: float = field(
        default=0.05, metadata={"help": "MPPI's lambda, relative to the spread of the costs of a step's samples"}
    )
    exploration: float = field(
        default=0.5,
        metadata={"help": "std of the sampled action noise, as a fraction of the action set's half-width"},
    )
    noise_hold: int = field(default=5, metadata={"help": "control steps each sampled noise value is held"})

    def __post_init__(self) -> None:
        as_floats(self, "temperature", "exploration")

    def check(self) -> None:
        check_limits(
            {
                "samples": (self.samples, 2, 65536),
                "mpc_iterations": (self.mpc_iterations, 1, 100),
                "noise_hold": (self.noise_hold, 1, 1000),
            }
        )
        check_numbers(
            {
                "temperature": (self.temperature, self.temperature > 0, "> 0"),
                "exploration": (self.exploration, self.exploration > 0, "> 0"),
            }
        )


@dataclass(frozen=True)
class OracleSettings:
    """The `oracle` method's own settings (its MPPI update is `mpc`'s)."""

    oracle_samples: int = field(
        default=64, metadata={"help": "action sequences the oracle rolls out per episode and MPC iteration"}
    )
    oracle_horizon: float = field(
        default=1.5, metadata={"help": "the oracle's planning horizon in s, rounded to control steps"}
    )
    field_edge: bool = field(
        default=False,
        metadata={
            "help": "the cost-to-go keeps out of the arena's margin, which the oracle's cost calls unsafe (off: its "
            "way may run along the very edge, where no safe plan can follow it)"
        },
    )
    rollout_threads: int = field(
        default=0,
        metadata={
            "help": "threads of MuJoCo's rollouts: 0 one per core, 1 the calling thread (the results do not depend "
            "on it)"
        },
    )

    def __post_init__(self) -> None:
        as_floats(self, "oracle_horizon")

    def check(self) -> None:
        check_limits(
            {"oracle_samples": (self.oracle_samples, 2, 65536), "rollout_threads": (self.rollout_threads, 0, 256)}
        )
        check_numbers({"oracle_horizon": (self.oracle_horizon, self.oracle_horizon > 0, "> 0")})

    @property
    def threads(self) -> int:
        """The rollout threads to run: `rollout_threads`, 0 meaning one per core."""
        return self.rollout_threads or CORES

    def steps(self, robot: RobotSpec) -> int:
        """The horizon in control steps, at least one."""
        return max(1, round(self.oracle_horizon / robot.control_timestep))
