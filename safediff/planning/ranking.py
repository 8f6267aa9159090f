"""How a control step's plans are ranked for the selection (`selection.select`), as
`PlannerConfig.ranking` names: by the learned value model (the paper's), or by the cost-to-go
around the obstacles the robot observes."""

from __future__ import annotations

import numpy as np
import torch

from envs import RobotSpec
from safediff.models.normaliser import Normaliser
from safediff.planning.cost_to_go import bilinear
from safediff.planning.fields import EpisodeFields
from safediff.planning.step import ControlStep


class ValueRanking:
    """The value model's prediction of each plan's return (paper eq. 17), at noise level 0."""

    def __init__(self, value: torch.nn.Module, state_dim: int):
        self.value, self.state_dim = value, state_dim

    def __call__(self, x: torch.Tensor, step: ControlStep, observations: list) -> torch.Tensor:
        """(E, B): the score of each plan of x (E*B, H, C), higher better."""
        levels = torch.zeros(x.shape[0], dtype=torch.long, device=x.device)
        return self.value(x[..., : self.state_dim], step.goals, levels).reshape(step.count, -1)

    def forget(self, episodes: list[int] | None = None) -> None:
        """Nothing is kept from one step to the next."""


class CostToGoRanking(EpisodeFields):
    """Minus the mean, over a plan's positions, of the shortest-path length from them to the goal
    around the static obstacles observed, each enlarged by the robot's radius and the margin (the
    oracle's field, `cost_to_go.DistanceField`). The value model learned a distance to the goal that
    knows no obstacle: a plan that stops behind one scores as well as one that goes around it, and
    a robot that must turn before it drives stays there. Each episode's field is built at its first
    step and again when its goal or its static obstacles change (`EpisodeFields`); moving obstacles
    are left to the safety stages."""

    def __init__(
        self, robot: RobotSpec, normaliser: Normaliser, inflation: float, episodes: int, goal_obstacles: str = "dropped"
    ):
        """`goal_obstacles`: `DistanceField.around`'s, what the field makes of an obstacle around the goal."""
        super().__init__(robot, inflation, episodes, goal_obstacles)
        self.normaliser = normaliser
        self.state_dim = robot.state_dim

    def __call__(self, x: torch.Tensor, step: ControlStep, observations: list) -> torch.Tensor:
        fields = [self.field(e, o) for e, o in zip(step.episodes, observations)]
        positions = self.normaliser.unnormalise(x[..., : self.state_dim].double(), "state")[..., self.position]
        points = positions.cpu().numpy().reshape(step.count, -1, 2)  # (E, B*H, 2)
        lengths = bilinear(np.stack([f.values for f in fields]), points, self.robot.arena, fields[0].cell)
        return -torch.as_tensor(lengths.reshape(step.count, step.batch, -1).mean(axis=-1), device=x.device)
