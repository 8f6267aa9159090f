"""What the safety stages of one control step are given, what they are built from, and what they
return: each stage judges the plans it was handed and says what it found, and the planner
(`Planner.act`) combines what the stages found; no stage writes into another's state."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import torch

from safediff.planning.regions import Regions

if TYPE_CHECKING:
    from envs import RobotSpec
    from safediff.models.normaliser import Normaliser
    from safediff.planning.config import PlannerConfig
    from safediff.planning.projection import ActionSetProjection, ProjectPositions


@dataclass(frozen=True)
class ControlStep:
    """One control step of E episodes with B plans each; plans are rows e * B + b, normalised."""

    episodes: list[int]
    batch: int
    states: torch.Tensor  # (E*B, state_dim) each plan's current state, normalised
    goals: torch.Tensor  # (E*B, 2) in the value model's goal units
    regions: Regions | None  # enlarged obstacles at plan steps 0..H-1, in metres; None without obstacles
    targets: torch.Tensor | None = None  # (E, 2) m: what each episode aims at, its goal or a waypoint; None: not given
    fields: torch.Tensor | None = None  # (E, G, G) each episode's `DistanceField.values`; None: unused

    @property
    def count(self) -> int:
        return len(self.episodes)

    def fix_first_state(self, x: torch.Tensor) -> torch.Tensor:
        """Every plan starts at its episode's current state (Algorithm 2)."""
        x = x.clone()
        x[:, 0, : self.states.shape[-1]] = self.states
        return x


@dataclass(frozen=True)
class StageResult:
    """What a safety stage found: the plans it returns, and what it says of them. None: the stage
    says nothing of it, and what an earlier stage of the same noise level said stands."""

    plans: torch.Tensor  # (E*B, H, C) normalised
    unsafe: torch.Tensor | None = None  # (E, B) plans it could not make safe
    safe_steps: torch.Tensor | None = None  # (E, B) plan steps before a plan's first violation
    first_actions: torch.Tensor | None = None  # (E*B, A) normalised: the action each plan starts with
    warm_start_from: torch.Tensor | None = None  # (E*B, H, C) what the next control step starts from
    # (E, B) plan steps before a plan's first contact (the bare obstacles, the arena's edge): the fallback's first rank
    contact_steps: torch.Tensor | None = None

    def then(self, later: StageResult) -> StageResult:
        """This result followed by a later stage's, which has the last word where it says anything."""
        return StageResult(
            later.plans,
            *(
                mine if theirs is None else theirs
                for mine, theirs in (
                    (self.unsafe, later.unsafe),
                    (self.safe_steps, later.safe_steps),
                    (self.first_actions, later.first_actions),
                    (self.warm_start_from, later.warm_start_from),
                    (self.contact_steps, later.contact_steps),
                )
            ),
        )


class SafetyStage(Protocol):
    """A stage that runs after the denoising update of the noise levels where it is `active`."""

    name: str  # its entry in `PlanRecord.timings`

    def active(self, level: int) -> bool: ...

    def __call__(self, x: torch.Tensor, before: torch.Tensor, step: ControlStep) -> StageResult:
        """Judge the plans `x` (E*B, H, C); `before`: the plans before this level's update."""


@dataclass(frozen=True)
class StageParts:
    """What a diffusion method's safety stages are built from (`Method.stages`)."""

    robot: RobotSpec
    config: PlannerConfig
    normaliser: Normaliser  # the plans' states
    action_normaliser: Normaliser  # the actions, of the inverse dynamics or of a states-actions plan
    inverse: torch.nn.Module | None  # the inverse dynamics; None where the plans hold their actions
    action_set: ActionSetProjection  # normalised actions onto the robot's action set
    projection: ProjectPositions  # the paper's stage, which other stages build on
    rollout: torch.nn.Module | None  # the forward model's rollouts of normalised plans, for the methods that need it


def steps_before(violated: torch.Tensor) -> torch.Tensor:
    """(E, B): the plan steps before the first violation in `violated` (E, B, H-1); H-1 where none."""
    steps = violated.shape[-1]
    first = torch.where(violated, torch.arange(steps, device=violated.device), steps)
    return first.min(dim=-1).values
