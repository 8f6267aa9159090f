"""The start of every control step's denoising (from noise, or warm-started from the last plans),
each episode's own noise, and one reverse step of the U-Net with the noise schedule."""

from __future__ import annotations

import torch

from safediff.models.schedule import NoiseSchedule


class EpisodeNoise:
    """Standard normal noise from each episode's own generator, so batching does not change it."""

    def __init__(self, seeds: list[int]):
        self.generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]

    def __len__(self) -> int:
        return len(self.generators)

    def draw(self, episodes: list[int], shape: tuple[int, ...]) -> torch.Tensor:
        return torch.cat([torch.randn(shape, generator=self.generators[e]) for e in episodes])


def shift_plans(plans: torch.Tensor) -> torch.Tensor:
    """Warm start: drop each plan's first step (now executed) and repeat its last one."""
    return torch.cat([plans[:, 1:], plans[:, -1:]], dim=1)


class WarmStart:
    """The plans a control step starts from, and how many denoising levels it runs.

    The first step of an episode starts from noise and runs all K levels; later ones shift the
    previous plans by one step, noise them to level K~ and run K~ levels (`levels` 0: always K).
    """

    def __init__(self, schedule: NoiseSchedule, levels: int, episodes: int):
        self.schedule, self.levels = schedule, levels
        self.previous: list[torch.Tensor | None] = [None] * episodes

    def initial(self, episodes: list[int], noise: torch.Tensor) -> tuple[torch.Tensor, int]:
        warm = [self.previous[e] for e in episodes]
        if not self.levels or any(w is None for w in warm):
            return noise, self.schedule.steps
        steps = torch.full((noise.shape[0],), self.levels - 1)
        return self.schedule.noise(torch.cat([shift_plans(w) for w in warm]), steps, noise), self.levels

    def remember(self, episodes: list[int], plans: torch.Tensor) -> None:
        """`plans` (E, B, H, C): what each episode starts from next time."""
        for i, e in enumerate(episodes):
            self.previous[e] = plans[i]

    def forget(self, episodes: list[int] | None = None) -> None:
        for e in range(len(self.previous)) if episodes is None else episodes:
            self.previous[e] = None


class Denoiser:
    """The U-Net's prediction turned into the mean and log variance of the next, less noisy plan."""

    def __init__(self, unet: torch.nn.Module, schedule: NoiseSchedule):
        self.unet, self.schedule = unet, schedule

    def __call__(self, x: torch.Tensor, steps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            return self.schedule.step(x, steps, self.unet(x, steps))
