"""The DDPM noise schedule (cosine, K steps) and what training and sampling need from it.

Steps are indexed k = 0..K-1 here, where k = 0 is the least noisy level: x_k is the
trajectory after k + 1 forward noising steps, as in Diffuser.
"""

from __future__ import annotations

import math

import torch

from safediff.config import PREDICTIONS, DiffusionConfig


def cosine_betas(steps: int, s: float = 0.008) -> torch.Tensor:
    """The cosine schedule of Nichol and Dhariwal (2021), betas clipped at 0.999."""
    t = torch.linspace(0, steps, steps + 1, dtype=torch.float64) / steps
    alphas_cumprod = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    alphas_cumprod = alphas_cumprod / alphas_cumprod[0]
    return torch.clip(1 - alphas_cumprod[1:] / alphas_cumprod[:-1], 0, 0.999)


class NoiseSchedule:
    """Forward noising q(x_k | x_0), the posterior q(x_k-1 | x_k, x_0), and x_0 from a prediction."""

    def __init__(self, config: DiffusionConfig):
        if config.prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {PREDICTIONS}, got {config.prediction!r}")
        if config.steps < 1:
            raise ValueError(f"diffusion steps must be at least 1, got {config.steps}")
        self.config = config
        self.steps = config.steps
        betas = cosine_betas(config.steps)
        alphas = 1 - betas
        cumprod = torch.cumprod(alphas, 0)
        previous = torch.cat([torch.ones(1, dtype=torch.float64), cumprod[:-1]])
        self.betas = betas.float()
        self.alphas_cumprod = cumprod.float()
        self.sqrt_cumprod = cumprod.sqrt().float()
        self.sqrt_one_minus_cumprod = (1 - cumprod).sqrt().float()
        self.posterior_variance = (betas * (1 - previous) / (1 - cumprod)).float()
        self.posterior_log_variance = torch.log(torch.clamp(betas * (1 - previous) / (1 - cumprod), min=1e-20)).float()
        self.posterior_x0 = (betas * previous.sqrt() / (1 - cumprod)).float()
        self.posterior_xk = ((1 - previous) * alphas.sqrt() / (1 - cumprod)).float()

    @staticmethod
    def _at(values: torch.Tensor, steps: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return values.to(like.device)[steps].reshape(-1, *([1] * (like.dim() - 1)))

    def noise(self, x0: torch.Tensor, steps: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Sample x_k ~ q(x_k | x_0) with the given standard-normal `noise`."""
        return self._at(self.sqrt_cumprod, steps, x0) * x0 + self._at(self.sqrt_one_minus_cumprod, steps, x0) * noise

    def target(self, x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """What the network is trained to predict."""
        return noise if self.config.prediction == "epsilon" else x0

    def predicted_x0(
        self, xk: torch.Tensor, steps: torch.Tensor, output: torch.Tensor, clip: bool = True
    ) -> torch.Tensor:
        """x_0 from the network's output, clipped to [-1, 1] where the configuration says so and `clip`."""
        if self.config.prediction == "epsilon":
            x0 = (xk - self._at(self.sqrt_one_minus_cumprod, steps, xk) * output) / self._at(
                self.sqrt_cumprod, steps, xk
            )
        else:
            x0 = output
        return x0.clamp(-1, 1) if self.config.clip_denoised and clip else x0

    def posterior(self, x0: torch.Tensor, xk: torch.Tensor, steps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log variance of q(x_k-1 | x_k, x_0)."""
        mean = self._at(self.posterior_x0, steps, xk) * x0 + self._at(self.posterior_xk, steps, xk) * xk
        return mean, self._at(self.posterior_log_variance, steps, xk)

    def step(self, xk: torch.Tensor, steps: torch.Tensor, output: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One reverse step from the network's `output`: the mean and log variance of x_k-1."""
        return self.posterior(self.predicted_x0(xk, steps, output), xk, steps)

    @staticmethod
    def sample(mean: torch.Tensor, log_variance: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        """x_k-1 from its mean and log variance; `noise` None at the last step (x_0 is the mean)."""
        return mean if noise is None else mean + (0.5 * log_variance).exp() * noise
