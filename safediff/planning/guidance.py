"""Value guidance (paper eq. 18): the posterior mean moved up the value model's gradient, or up that
of the value's own target computed from the cost-to-go (`CostToGoValue`)."""

from __future__ import annotations

import torch

from envs import RobotSpec
from safediff.models.normaliser import Normaliser
from safediff.models.schedule import NoiseSchedule
from safediff.planning.cost_to_go import bilinear_torch
from safediff.planning.config import PlannerConfig
from safediff.planning.samplers import Jump
from safediff.planning.step import ControlStep


class CostToGoValue:
    """The value model's own target (`training.trainer.Value`: minus the RMS distance to the goal over
    the plan, in arena units) with the shortest-path length around the observed static obstacles
    (`step.fields`) in place of the straight line. Where the goal is in sight the two agree; behind an
    obstacle this one climbs towards the way around it, which the learned value, fitted to random data
    with no obstacle, does not know. Differentiable in the plans (bilinear in the field)."""

    def __init__(self, robot: RobotSpec, normaliser: Normaliser):
        self.robot, self.normaliser = robot, normaliser
        self.position = list(robot.position_indices)

    def __call__(self, states: torch.Tensor, step: ControlStep) -> torch.Tensor:
        """(E*B,) for plans' normalised states (E*B, H, S)."""
        metres = self.normaliser.unnormalise(states, "state")[..., self.position]
        points = metres.reshape(step.count, -1, 2)
        arena = self.robot.arena
        cell = 2 * arena / (step.fields.shape[1] - 1)  # the grid spans the arena
        lengths = bilinear_torch(step.fields, points, arena, cell).reshape(metres.shape[:2])
        return -(lengths**2).mean(dim=-1).clamp(min=1e-12).sqrt() / self.robot.arena


class ValueGuidance:
    """mean + s * Sigma_k * grad V(mean, g), `guide_steps` times; none in the last `unguided_last`
    network passes of a control step. Sigma_k is DDPM's posterior variance at the pass's level k,
    so a DDIM jump from level k is guided as DDPM's step from it would be. With `noisy`, the
    plans guided are the pass's noisy input, read by the value model at its level k, and the
    U-Net then denoises the guided plans (classifier guidance on x_k)."""

    def __init__(
        self,
        value: torch.nn.Module,
        state_dim: int,
        config: PlannerConfig,
        schedule: NoiseSchedule,
        unguided_last: int,
        cost_to_go: CostToGoValue | None = None,
    ):
        """`cost_to_go`: climbed instead of `value` where given (`PlannerConfig.guide_by`)."""
        self.value, self.state_dim, self.config, self.unguided_last = value, state_dim, config, unguided_last
        self.cost_to_go = cost_to_go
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
                states = point[..., : self.state_dim]
                score = (
                    self.value(states, step.goals.clone(), steps.clone())
                    if self.cost_to_go is None
                    else self.cost_to_go(states, step)
                )
                (gradient,) = torch.autograd.grad(score.sum(), point)
            if self.config.scale_by_variance:
                gradient = gradient * log_variance.exp()
            mean = mean + self.config.scale * gradient
        return mean
