"""How a control step walks down the noise levels: the paper's DDPM sampler, one level per network
pass, DDIM's (Song, Meng and Ermon 2021), which jumps between levels of the same trained model
and so plans with fewer passes, or one pass of a model distilled from the guided DDIM sampler
(`safediff.planning.distillation`), which needs no guidance.

A sampler lists the jumps of a control step (`jumps`) and turns the U-Net's output at a jump's
level into the mean and log variance of the plan at the level it lands on (`step`). The noise
schedule (`safediff.models.schedule`) is the model's; the sampler is only how it is walked.
DDIM with eta 1 over every level is DDPM (the same posterior, rearranged; tests check it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import torch

from safediff.models.schedule import NoiseSchedule


@dataclass(frozen=True)
class Jump:
    """One network pass: from the noise level `level` to `to` (-1: the clean plan). `distilled`:
    a pass of the distilled model, whose plan is the guided sampler's, so it is not guided again."""

    level: int
    to: int
    distilled: bool = False


class Sampler(Protocol):
    def jumps(self, start: int, passes: int) -> list[Jump]:
        """The control step's jumps from level `start` to the clean plan, in `passes` network passes."""

    def step(self, x: torch.Tensor, jump: Jump, output: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean and log variance of the plans at `jump.to`, from the U-Net's `output` at `jump.level`."""


class DDPM:
    """The paper's sampler (Algorithm 2): ancestral sampling, one level per pass."""

    def __init__(self, schedule: NoiseSchedule):
        self.schedule = schedule

    def jumps(self, start: int, passes: int) -> list[Jump]:
        if passes != start + 1:
            raise ValueError(f"DDPM walks every level: from level {start} that is {start + 1} passes, not {passes}")
        return [Jump(level, level - 1) for level in range(start, -1, -1)]

    def step(self, x: torch.Tensor, jump: Jump, output: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.schedule.step(x, torch.full((x.shape[0],), jump.level, device=x.device), output)


class DDIM:
    """Jumps between evenly spaced levels (the "trailing" spacing: the first pass at the start level,
    the last one landing on the clean plan). `eta` scales the noise each jump adds: 0 is the
    deterministic sampler, 1 DDPM's posterior variance for the jump."""

    def __init__(self, schedule: NoiseSchedule, eta: float):
        self.schedule, self.eta = schedule, eta
        self.alphas_cumprod = schedule.alphas_cumprod.double()

    def jumps(self, start: int, passes: int) -> list[Jump]:
        if not 1 <= passes <= start + 1:
            raise ValueError(f"DDIM from level {start} takes 1 to {start + 1} passes, not {passes}")
        levels = [round((start + 1) * (passes - i) / passes) - 1 for i in range(passes)]
        return [Jump(level, to) for level, to in zip(levels, [*levels[1:], -1])]

    def _cumprod(self, level: int) -> float:
        return 1.0 if level < 0 else float(self.alphas_cumprod[level])

    def step(self, x: torch.Tensor, jump: Jump, output: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x0 = self.schedule.predicted_x0(x, torch.full((x.shape[0],), jump.level, device=x.device), output)
        start, end = self._cumprod(jump.level), self._cumprod(jump.to)
        noise = (x - start**0.5 * x0) / (1 - start) ** 0.5  # the noise x0 implies, after clipping
        variance = self.eta**2 * (1 - end) / (1 - start) * (1 - start / end)
        mean = end**0.5 * x0 + max(1 - end - variance, 0.0) ** 0.5 * noise
        return mean, torch.full((x.shape[0], 1, 1), math.log(max(variance, 1e-20)), device=x.device)


class Distilled(DDIM):
    """DDIM, but from the level the distilled model learned (`level`) one pass of it to the clean
    plan: its output is the noise that takes its input to the guided sampler's plan, and DDIM's
    jump to the clean plan (deterministic at any eta) turns it into that plan."""

    def __init__(self, schedule: NoiseSchedule, eta: float, level: int):
        super().__init__(schedule, eta)
        self.level = level

    def jumps(self, start: int, passes: int) -> list[Jump]:
        if start == self.level and passes == 1:
            return [Jump(start, -1, distilled=True)]
        return super().jumps(start, passes)


def sampler_for(name: str, schedule: NoiseSchedule, eta: float, distilled_level: int = 0) -> Sampler:
    """`distilled_level`: the level the distilled model learned, for the distilled sampler."""
    if name == "ddpm":
        return DDPM(schedule)
    return DDIM(schedule, eta) if name == "ddim" else Distilled(schedule, eta, distilled_level)
