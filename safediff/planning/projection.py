"""The paper's safety stage: every planned position moved out of the unsafe regions (Algorithm 1).

It works in metres, so circles stay circles whatever the scaling of the axes. The velocities
move with the positions (central differences of the shift), and a state-action plan's actions
are projected onto the action set, so the projected plan stays as consistent as it was.
"""

from __future__ import annotations

import torch

from envs import RobotSpec
from safediff.models.normaliser import Normaliser
from safediff.planning.regions import project
from safediff.planning.step import ControlStep, StageResult, steps_before


class ActionSetProjection:
    """`envs.ActionSet.project` in torch, on normalised actions: a clip in the set's rotated coordinates."""

    def __init__(self, robot: RobotSpec, normaliser: Normaliser):
        self.actions, self.normaliser = robot.actions, normaliser

    def __call__(self, normalised: torch.Tensor) -> torch.Tensor:
        return self.normaliser.normalise(
            self.actions.project(self.normaliser.unnormalise(normalised, "action"), xp=torch), "action"
        )


class ProjectPositions:
    name = "project"

    def __init__(
        self,
        robot: RobotSpec,
        normaliser: Normaliser,
        actions: ActionSetProjection | None,
        iterations: int = 10,
        consistent_velocities: bool = True,
        device: torch.device | str = "cpu",
    ):
        """`actions`: where plans hold actions, their projection onto the action set; `iterations`:
        projection passes where enlarged regions overlap; `consistent_velocities`: move the
        velocities with the positions; `device`: the plans'."""
        self.robot, self.actions = robot, actions
        self.iterations, self.consistent_velocities = iterations, consistent_velocities
        self.state_dim = robot.state_dim
        self.position = list(robot.position_indices)
        self.velocity = list(robot.velocity_indices)
        self.device = torch.device(device)
        self.position_bound = torch.tensor([robot.state[i].bound for i in self.position], device=self.device)
        self.velocity_bound = torch.tensor([robot.state[i].bound for i in self.velocity], device=self.device)

    def active(self, level: int) -> bool:
        return True

    def metres(self, x: torch.Tensor) -> torch.Tensor:
        """The planned positions (N, H, 2) in metres."""
        return x[..., self.position] * self.position_bound

    def shifted(self, x: torch.Tensor, shift: torch.Tensor, velocities: bool) -> torch.Tensor:
        """Plans (E*B, H, C) with positions moved by `shift` (E, B, H, 2) m, and with `velocities`
        the velocities moved along (central differences of the shift)."""
        horizon = shift.shape[2]
        metres = self.metres(x).reshape(shift.shape)
        x = x.clone()
        x[..., self.position] = ((metres + shift) / self.position_bound).reshape(-1, horizon, 2)
        if velocities:
            padded = torch.cat([shift, shift[:, :, -1:]], dim=2)
            velocity_shift = (padded[:, :, 2:] - padded[:, :, :-2]) / (2 * self.robot.control_timestep)
            velocity_shift = torch.cat([torch.zeros_like(shift[:, :, :1]), velocity_shift], dim=2)
            x[..., self.velocity] = x[..., self.velocity] + (velocity_shift / self.velocity_bound).reshape(
                -1, horizon, 2
            )
        return x

    def __call__(self, x: torch.Tensor, before: torch.Tensor, step: ControlStep) -> StageResult:
        """Plans (E*B, H, C) with positions outside every region, and those it could not fix."""
        unsafe = torch.zeros(step.count, step.batch, dtype=torch.bool, device=x.device)
        if self.actions is not None:
            x = x.clone()
            x[..., self.state_dim :] = self.actions(x[..., self.state_dim :])
        if step.regions is None:
            return StageResult(x, unsafe)
        horizon = x.shape[1]
        metres = self.metres(x).reshape(step.count, step.batch, horizon, 2)
        moved, inside = project(metres[:, :, 1:], step.regions.ahead(), self.iterations)
        shift = torch.cat([torch.zeros_like(moved[:, :, :1]), moved - metres[:, :, 1:]], dim=2)
        x = self.shifted(x, shift, self.consistent_velocities)
        return StageResult(x, inside.any(dim=-1), steps_before(inside))
