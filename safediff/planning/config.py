"""The planner's settings. Which methods there are, and what each runs, is the registry's
(`safediff.planning.methods`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SELECTIONS = ("value", "unmoved")
UNMOVED_TOLERANCE = 0.02  # m: a plan the safety stages moved less than this is the model's own (README)


@dataclass(frozen=True)
class PlannerConfig:
    method: str = "projection"
    batch: int = 16  # B, plans per episode
    scale: float = 100.0  # s, guidance scale
    guide_steps: int = 1  # the reference: 2; 1 was measured as good and costs half (README, "Speed")
    unguided_last: int = 2  # no guidance in the last denoising steps
    scale_by_variance: bool = True
    # K~, denoising steps after the first control step (the reference: 10; measured, README);
    # 0 plans from noise every step
    warm_start: int = 3
    guidance: bool = True
    margin: float = 0.2  # m, safety distance added to the robot's radius
    iterations: int = 10  # projection passes where enlarged regions overlap
    consistent_velocities: bool = True  # move velocities with the projected positions
    feasible_levels: int = 1  # make plans feasible in the last this many denoising levels
    evade_steps: int = 5  # steps of an evasive manoeuvre before it returns to the action set's centre
    feasible_passes: int = 1  # rollouts per level (more alternate with the projection; measured worse, README)
    barrier_rate: float = 1.0  # gamma of the barrier condition h(x') >= (1 - gamma) h(x) at each denoising update
    samples: int = 256  # action sequences sampled per episode and MPC iteration
    mpc_iterations: int = 1  # MPPI updates per control step (the first step of an episode: 4 times as many)
    temperature: float = 0.05  # MPPI's lambda, relative to the spread of the costs of a step's samples
    exploration: float = 0.5  # std of the sampled action noise, as a fraction of the action set's half-width
    noise_hold: int = 5  # control steps each sampled noise value is held
    trace: bool = True  # run the networks as traced TorchScript: the same numbers, less per-call overhead on CPU
    # value: the safe plan of highest value (the paper); unmoved: of the safe plans, those the
    # last safety stages moved by at most UNMOVED_TOLERANCE, else the least moved (README, "Results")
    selection: str = "value"

    def __post_init__(self) -> None:
        for name in (
            "scale",
            "margin",
            "barrier_rate",
            "temperature",
            "exploration",
        ):  # s = 100 and s = 100.0 are one setting, in results files too
            object.__setattr__(self, name, float(getattr(self, name)))

    def check(self, diffusion_steps: int) -> None:
        """Refuse settings out of their range; the method is the registry's to check (`methods.get_method`)."""
        if self.selection not in SELECTIONS:
            raise ValueError(f"unknown selection {self.selection!r}; valid selections: {list(SELECTIONS)}")
        limits = {
            "batch": (self.batch, 1, 4096),
            "guide_steps": (self.guide_steps, 0, 100),
            "warm_start": (self.warm_start, 0, diffusion_steps),
            "unguided_last": (self.unguided_last, 0, diffusion_steps),
            "iterations": (self.iterations, 1, 1000),
            "feasible_levels": (self.feasible_levels, 1, diffusion_steps),
            "feasible_passes": (self.feasible_passes, 1, 100),
            "evade_steps": (self.evade_steps, 0, 1000),
            "samples": (self.samples, 2, 65536),
            "mpc_iterations": (self.mpc_iterations, 1, 100),
            "noise_hold": (self.noise_hold, 1, 1000),
        }
        for name, (value, low, high) in limits.items():
            if not (low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}], got {value}")
        numbers = {
            "scale": (self.scale >= 0, ">= 0"),
            "margin": (self.margin >= 0, ">= 0"),
            "barrier_rate": (0 < self.barrier_rate <= 1, "in (0, 1]"),
            "temperature": (self.temperature > 0, "> 0"),
            "exploration": (self.exploration > 0, "> 0"),
        }
        for name, (holds, rule) in numbers.items():
            if not (np.isfinite(getattr(self, name)) and holds):
                raise ValueError(f"{name} must be a finite number {rule}, got {getattr(self, name)}")
