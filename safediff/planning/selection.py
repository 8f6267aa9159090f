"""Which plan an episode executes, and the action that starts it."""

from __future__ import annotations

import numpy as np
import torch

from envs import RobotSpec
from safediff.models.normaliser import Normaliser
from safediff.planning.config import UNMOVED_TOLERANCE


def select(
    values: torch.Tensor,
    unsafe: torch.Tensor,
    safe_steps: torch.Tensor | None = None,
    moved: torch.Tensor | None = None,
    tolerance: float = UNMOVED_TOLERANCE,
    contact_steps: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per episode, the plan of highest value among the safe ones, (E, B) -> (E,). With `moved`
    (m, how far the last safety stages moved each plan's positions), only the safe plans moved
    by at most `tolerance`, else the least moved: a plan the projection left in place is the
    diffusion model's own, whose states and actions agree, where a moved plan's actions (and,
    for the robot, its turns) were made for states it no longer has. When none is safe (the
    fallback, reported as `PlanRecord.fallback`): the best-valued of the plans that stay safe
    for the most steps, as every safety stage counts them (with `contact_steps`, of those that stay
    out of contact the longest); without a safety stage (`diffuser`), the plan of highest value."""
    candidates = ~unsafe
    if moved is not None:
        unmoved = candidates & (moved <= tolerance)
        least = moved.masked_fill(~candidates, float("inf")).amin(dim=1, keepdim=True)
        candidates = torch.where(unmoved.any(dim=1, keepdim=True), unmoved, candidates & (moved == least))
    if safe_steps is not None:
        rank = (
            safe_steps if contact_steps is None else fallback_rank(safe_steps, contact_steps, int(safe_steps.max()) + 1)
        )
        candidates = candidates | (unsafe.all(dim=1, keepdim=True) & (rank == rank.max(dim=1, keepdim=True).values))
    ranked = values.masked_fill(~candidates, float("-inf"))
    return torch.where(candidates.any(dim=1, keepdim=True), ranked, values).argmax(dim=1)


def fallback_rank(safe_steps: torch.Tensor, contact_steps: torch.Tensor, beyond: int) -> torch.Tensor:
    """Plans ordered by the steps they stay out of contact, then by those they stay safe (the oracle's
    order), as one number each, the larger the better; `beyond`: more than any plan's safe steps."""
    return contact_steps * beyond + safe_steps


class FirstAction:
    """The action between a plan's first two states: its own (w/o ID) or the inverse dynamics' (w/ ID)."""

    def __init__(self, robot: RobotSpec, inverse: torch.nn.Module | None, normaliser: Normaliser):
        self.robot, self.inverse, self.normaliser = robot, inverse, normaliser
        self.state_dim = robot.state_dim

    def __call__(self, x: torch.Tensor, chosen: torch.Tensor, given: torch.Tensor | None = None) -> np.ndarray:
        """Physical actions (E, action_dim), inside the action set, of the chosen plans of x (E*B, H, C);
        `given` (E*B, A): the actions a safety stage already chose for every plan."""
        if given is not None:
            first = given
        elif self.inverse is None:
            first = x[:, 0, self.state_dim :]
        else:
            # For every plan, not only the chosen ones: a matrix product's rounding depends on its
            # number of rows, and E rows here against 1 alone would make batched evaluation differ.
            with torch.no_grad():
                first = self.inverse(x[:, 0, : self.state_dim], x[:, 1, : self.state_dim])
        count = chosen.shape[0]
        best = first.reshape(count, -1, first.shape[-1])[torch.arange(count, device=chosen.device), chosen]
        return self.robot.actions.project(self.normaliser.unnormalise(best.double(), "action").cpu().numpy())
