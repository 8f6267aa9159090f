"""Value guidance (paper eq. 18): the posterior mean moved up the value model's gradient."""

from __future__ import annotations

import torch

from safediff.planning.config import PlannerConfig
from safediff.planning.step import ControlStep


class ValueGuidance:
    """mean + s * Sigma_k * grad V(mean, g), `guide_steps` times; none in the last `unguided_last` levels."""

    def __init__(self, value: torch.nn.Module, state_dim: int, config: PlannerConfig):
        self.value, self.state_dim, self.config = value, state_dim, config

    def active(self, level: int) -> bool:
        config = self.config
        return config.guidance and config.guide_steps > 0 and level >= config.unguided_last

    def __call__(self, mean: torch.Tensor, log_variance: torch.Tensor, level: int, step: ControlStep) -> torch.Tensor:
        # The value model was trained on plans noised to level k; the mean is one level less noisy.
        steps = torch.full((mean.shape[0],), max(level - 1, 0))
        for _ in range(self.config.guide_steps):
            with torch.enable_grad():
                point = mean.detach().requires_grad_(True)
                (gradient,) = torch.autograd.grad(
                    self.value(point[..., : self.state_dim], step.goals, steps).sum(), point
                )
            if self.config.scale_by_variance:
                gradient = gradient * log_variance.exp()
            mean = mean + self.config.scale * gradient
        return mean
