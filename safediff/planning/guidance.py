"""Value guidance (paper eq. 18): the posterior mean moved up the value model's gradient."""

from __future__ import annotations

import torch

from safediff.models.schedule import NoiseSchedule
from safediff.planning.config import PlannerConfig
from safediff.planning.samplers import Jump
from safediff.planning.step import ControlStep


class ValueGuidance:
    """mean + s * Sigma_k * grad V(mean, g), `guide_steps` times; none in the last `unguided_last`
    network passes of a control step. Sigma_k is DDPM's posterior variance at the pass's level k,
    so a DDIM jump from level k is guided as DDPM's step from it would be. With `noisy`, the
    plans guided are the pass's noisy input, read by the value model at its level k, and the
    U-Net then denoises the guided plans (classifier guidance on x_k)."""

    def __init__(
        self, value: torch.nn.Module, state_dim: int, config: PlannerConfig, schedule: NoiseSchedule, unguided_last: int
    ):
        self.value, self.state_dim, self.config, self.unguided_last = value, state_dim, config, unguided_last
        self.log_variances = schedule.posterior_log_variance

    def active(self, remaining: int) -> bool:
        """`remaining`: the network passes of the control step after this one."""
        config = self.config
        return config.guidance and config.guide_steps > 0 and remaining >= self.unguided_last

    def __call__(self, mean: torch.Tensor, jump: Jump, step: ControlStep, noisy: bool = False) -> torch.Tensor:
        # The value model was trained on plans noised to level k; the mean is at the jump's end.
        steps = torch.full((mean.shape[0],), jump.level if noisy else max(jump.to, 0), device=mean.device)
        log_variance = self.log_variances[jump.level]
        for _ in range(self.config.guide_steps):
            # The planner runs in inference mode; its tensors are cloned into ones autograd may record.
            with torch.inference_mode(False), torch.enable_grad():
                point = mean.clone().requires_grad_(True)
                (gradient,) = torch.autograd.grad(
                    self.value(point[..., : self.state_dim], step.goals.clone(), steps.clone()).sum(), point
                )
            if self.config.scale_by_variance:
                gradient = gradient * log_variance.exp()
            mean = mean + self.config.scale * gradient
        return mean
