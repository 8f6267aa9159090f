"""The guided sampler a one-pass model is distilled from (`safediff train distilled`).

`feasible`'s DDIM sampler takes two U-Net passes and a value gradient from a warm start. The
distilled model (`GoalConditionedUNet`) is trained to make the plan this sampler makes from the
same noisy plan, in one pass, with the goal as its input instead of the guidance: the planner's
`distilled` sampler then takes one network pass and no gradient (`samplers.Distilled`). The
sampler here is the planner's denoising without its safety stages (the obstacles are the
planner's, never the models'), deterministic (DDIM with eta 0), so a noisy plan and a goal have
one target.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import torch

from safediff.models.checkpoint import Models
from safediff.models.schedule import NoiseSchedule
from safediff.planning.config import PlannerConfig
from safediff.planning.denoising import Denoiser
from safediff.planning.guidance import ValueGuidance
from safediff.planning.samplers import DDIM
from safediff.planning.step import ControlStep

# The settings of the sampler distilled: they and the teacher's weights are what a distilled model records.
TEACHER_SETTINGS = ("scale", "guide_steps", "scale_by_variance", "guidance")


def teacher_settings(config: PlannerConfig) -> dict:
    """What a distilled model records of the sampler it learned, and the planner checks (an episode's
    first step, from noise, is DDIM's: its passes are not the model's)."""
    shared = {name: getattr(config, name) for name in TEACHER_SETTINGS}
    denoising = {
        name: value
        for name, value in asdict(config.denoising).items()
        if name.startswith("ddim_") and name != "ddim_cold_steps"
    }
    return {**shared, **denoising}


def teacher_fingerprint(models: Models) -> str:
    return models.fingerprint_of("diffusion", "value")


class AtLevel(torch.nn.Module):
    """The distilled model at the one level it learned: its diffusion-step embedding is then a
    constant, which a traced and frozen network computes once (a tenth of a pass, docs/speed.md)."""

    def __init__(self, network: torch.nn.Module, level: int):
        super().__init__()
        self.network = network
        self.register_buffer("level", torch.tensor([level], device=next(network.parameters()).device))

    def forward(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return self.network(x, goals, self.level)  # the U-Net broadcasts one step's embedding over the batch


class GuidedSampler:
    """The DDIM sampler with value guidance (`config`'s settings), from plans at its level to clean plans.

    `guidance_boost` multiplies the guidance scale: a one-pass model trained on the sampler's plans
    learns only part of the guidance's shift from the unguided jump, and plans in closed loop as the
    sampler does when it learns from a sampler guided more strongly (the quadrotor's, docs/lab-notes.md).
    `settings` are still `config`'s: the planner's, which the model stands in for."""

    def __init__(
        self, models: Models, config: PlannerConfig = PlannerConfig(method="feasible"), guidance_boost: float = 1.0
    ):
        config = replace(config, denoising=replace(config.denoising, sampler="ddim"))
        denoising = config.denoising
        if denoising.ddim_eta != 0 or denoising.ddim_guide != "mean":
            raise ValueError(
                "a distilled model learns the deterministic sampler that guides the denoised plans: ddim_eta 0 and "
                f"ddim_guide mean, not {denoising.ddim_eta} and {denoising.ddim_guide}"
            )
        device = models.device
        self.schedule = schedule = NoiseSchedule(models.diffusion.diffusion)
        config.check(schedule.steps)
        self.settings, self.fingerprint = teacher_settings(config), teacher_fingerprint(models)
        self.level, self.passes, self.state_dim = denoising.ddim_level, denoising.ddim_steps, models.robot.state_dim
        self.unet = models.diffusion.network(device).requires_grad_(False)
        value = models.value.network(device).requires_grad_(False)
        self.goal_scale = models.value.extra["goal_scale"]
        self.sampler = DDIM(schedule, 0.0)
        self.denoiser = Denoiser(self.unet, self.sampler)
        self.guidance_boost = guidance_boost
        boosted = replace(config, scale=config.scale * guidance_boost)
        self.guidance = ValueGuidance(value, self.state_dim, boosted, schedule, denoising.ddim_unguided_last)

    @torch.no_grad()  # but the guidance's gradient, which turns it back on
    def __call__(self, x: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Clean plans from normalised plans `x` (N, H, C) at the sampler's level, whose first states
        are the current ones, towards `goals` (N, 2) in the value model's units."""
        step = ControlStep(list(range(len(x))), 1, x[:, 0, : self.state_dim], goals, None)
        for remaining, jump in zip(reversed(range(self.passes)), self.sampler.jumps(self.level, self.passes)):
            mean, _ = self.denoiser(x, jump)
            if self.guidance.active(remaining):
                mean = self.guidance(mean, jump, step)
            x = step.fix_first_state(mean)
        return x
