"""The planner's settings, and the safety methods it can run.

A method is a choice of the stages that follow every denoising step (`safediff.planning.planner`):
- `diffuser`: none, the Diffuser baseline;
- `projection`: the paper's projection of the plan's positions out of the unsafe regions, with
  the velocities moved along and a state-action plan's actions projected onto the action set;
- `feasible`: the projection, then the plan made one the robot can follow (feasible actions
  rolled out through the learned forward model), checked at and between its steps
  (`safediff.planning.feasibility`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHODS = ("projection", "diffuser", "feasible")  # the paper's method first: the default
NEEDS_DYNAMICS = ("feasible",)  # methods that roll plans out through the forward model


@dataclass(frozen=True)
class PlannerConfig:
    method: str = "projection"
    batch: int = 16  # B, plans per episode
    scale: float = 100.0  # s, guidance scale
    guide_steps: int = 1  # the reference: 2; 1 was measured as good and costs half (README, "Speed")
    unguided_last: int = 2  # no guidance in the last denoising steps
    scale_by_variance: bool = True
    warm_start: int = 3  # K~, denoising steps after the first control step (the reference: 10; measured, README); 0 plans from noise every step
    guidance: bool = True
    margin: float = 0.2  # m, safety distance added to the robot's radius
    iterations: int = 10  # projection passes where enlarged regions overlap
    consistent_velocities: bool = True  # move velocities with the projected positions
    feasible_levels: int = 1  # `feasible`: make plans feasible in the last this many denoising levels
    evade_steps: int = 5  # `feasible`: steps of an evasive manoeuvre before it returns to the action set's centre
    feasible_passes: int = 1  # `feasible`: rollouts per level (more alternate with the projection; measured worse, README)
    trace: bool = True  # run the networks as traced TorchScript: the same numbers, less per-call overhead on CPU

    def __post_init__(self) -> None:
        for name in ("scale", "margin"):  # s = 100 and s = 100.0 are one setting, in results files too
            object.__setattr__(self, name, float(getattr(self, name)))

    def check(self, diffusion_steps: int) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; valid methods: {list(METHODS)}")
        limits = {
            "batch": (self.batch, 1, 4096),
            "guide_steps": (self.guide_steps, 0, 100),
            "warm_start": (self.warm_start, 0, diffusion_steps),
            "unguided_last": (self.unguided_last, 0, diffusion_steps),
            "iterations": (self.iterations, 1, 1000),
            "feasible_levels": (self.feasible_levels, 1, diffusion_steps),
            "feasible_passes": (self.feasible_passes, 1, 100),
            "evade_steps": (self.evade_steps, 0, 1000),
        }
        for name, (value, low, high) in limits.items():
            if not (low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}], got {value}")
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise ValueError(f"scale must be a finite number >= 0, got {self.scale}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {self.margin}")
