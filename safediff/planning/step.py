"""What the stages of one control step share."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from safediff.planning.regions import Regions


@dataclass
class ControlStep:
    """One control step of E episodes with B plans each; plans are rows e * B + b, normalised."""

    episodes: list[int]
    batch: int
    states: torch.Tensor  # (E*B, state_dim) each plan's current state, normalised
    goals: torch.Tensor  # (E*B, 2) in the value model's goal units
    regions: Regions | None  # enlarged obstacles at plan steps 0..H-1, in metres; None without obstacles
    unsafe: torch.Tensor  # (E, B) plans the last safety stage could not make safe
    warm_start_from: torch.Tensor | None = (
        None  # (E*B, H, C) what the next control step starts from, where a stage replaced the denoised plans
    )
    first_actions: torch.Tensor | None = (
        None  # (E*B, A) normalised, where a stage fixed the action each plan starts with
    )
    safe_steps: torch.Tensor | None = (
        None  # (E, B) plan steps before a plan's first violation, where a stage measured it
    )
    before_update: torch.Tensor | None = (
        None  # (E*B, H, C) the plans before this noise level's update (the `cbf` stage constrains the update)
    )

    @property
    def count(self) -> int:
        return len(self.episodes)

    def fix_first_state(self, x: torch.Tensor) -> torch.Tensor:
        """Every plan starts at its episode's current state (Algorithm 2)."""
        x = x.clone()
        x[:, 0, : self.states.shape[-1]] = self.states
        return x


def steps_before(violated: torch.Tensor) -> torch.Tensor:
    """(E, B): the plan steps before the first violation in `violated` (E, B, H-1); H-1 where none."""
    steps = violated.shape[-1]
    first = torch.where(violated, torch.arange(steps), steps)
    return first.min(dim=-1).values
