"""The start of every control step's denoising (from noise, or warm-started from the last plans),
each episode's own noise, and one network pass of the U-Net with the sampler."""

from __future__ import annotations

import torch

from safediff.models.schedule import NoiseSchedule
from safediff.planning.samplers import Jump, Sampler


class EpisodeNoise:
    """Standard normal noise from each episode's own generator, so batching does not change it. The
    generators are the CPU's and the draw is moved to `device`, so a seed draws the same noise on
    every device."""

    def __init__(self, seeds: list[int], device: torch.device | str = "cpu"):
        self.generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]
        self.device = torch.device(device)

    def __len__(self) -> int:
        return len(self.generators)

    def draw(self, episodes: list[int], shape: tuple[int, ...]) -> torch.Tensor:
        return torch.cat([torch.randn(shape, generator=self.generators[e]) for e in episodes]).to(self.device)


def shift_plans(plans: torch.Tensor) -> torch.Tensor:
    """Warm start: drop each plan's first step (now executed) and repeat its last one."""
    return torch.cat([plans[:, 1:], plans[:, -1:]], dim=1)


class WarmStart:
    """The plans a control step starts from, the noise level they are at and the network passes down
    from it.

    The first step of an episode starts from noise at the top level K-1 (`cold_passes` passes);
    later ones shift the previous plans by one step and noise them to `warm_level`
    (`warm_passes` passes). `warm_passes` 0: every step starts from noise. The first `from_chosen`
    plans start from the plan the episode executed, the others from their own.
    """

    def __init__(
        self,
        schedule: NoiseSchedule,
        warm_level: int,
        warm_passes: int,
        cold_passes: int,
        episodes: int,
        from_chosen: int = 0,
    ):
        self.schedule, self.warm_level, self.warm_passes, self.cold_passes, self.from_chosen = (
            schedule,
            warm_level,
            warm_passes,
            cold_passes,
            from_chosen,
        )
        self.previous: list[torch.Tensor | None] = [None] * episodes

    def initial(self, episodes: list[int], noise: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        """The plans, their noise level and the network passes to the clean plan."""
        warm = [self.previous[e] for e in episodes]
        if not self.warm_passes or any(w is None for w in warm):
            return noise, self.schedule.steps - 1, self.cold_passes
        steps = torch.full((noise.shape[0],), self.warm_level, device=noise.device)
        x = self.schedule.noise(torch.cat([shift_plans(w) for w in warm]), steps, noise)
        return x, self.warm_level, self.warm_passes

    def remember(self, episodes: list[int], plans: torch.Tensor, chosen: torch.Tensor) -> None:
        """`plans` (E, B, H, C): what each episode starts from next time; `chosen` (E,): the plans executed."""
        if self.from_chosen:
            plans = plans.clone()
            plans[:, : self.from_chosen] = plans[torch.arange(len(plans), device=plans.device), chosen][:, None]
        for i, e in enumerate(episodes):
            self.previous[e] = plans[i]

    def forget(self, episodes: list[int] | None = None) -> None:
        for e in range(len(self.previous)) if episodes is None else episodes:
            self.previous[e] = None


class Denoiser:
    """The U-Net's prediction turned by the sampler into the mean and log variance of the next, less
    noisy plan; a distilled jump's prediction is the distilled model's, which reads the goals."""

    def __init__(self, unet: torch.nn.Module, sampler: Sampler, distilled: torch.nn.Module | None = None):
        self.unet, self.sampler, self.distilled = unet, sampler, distilled

    def __call__(
        self, x: torch.Tensor, jump: Jump, goals: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        levels = torch.full((x.shape[0],), jump.level, device=x.device)
        with torch.no_grad():
            output = self.distilled(x, goals) if jump.distilled else self.unet(x, levels)  # at its level
            return self.sampler.step(x, jump, output)
