"""Which planner runs a method, and one episode's planner for use from Python."""

from __future__ import annotations

import numpy as np

from safediff.models.checkpoint import Models
from safediff.planning.base import BatchPlanner, PlanRecord
from safediff.planning.config import PlannerConfig
from safediff.planning.methods import method_for
from safediff.planning.planner import Planner


def make_planner(models: Models, config: PlannerConfig, seeds: list[int]) -> BatchPlanner:
    """The planner of the method (`safediff.planning.methods`): the diffusion planner with the
    method's safety stages, or a planner of its own; each plans many episodes at once."""
    method = method_for(config.method, models)
    return Planner(models, config, seeds) if method.planner is None else method.planner(models, config, seeds)


class Policy:
    """One episode's planner: `policy.act(observation) -> action`, for the task's observation
    dictionary or a flat Gymnasium observation (`envs.unflatten_observation` reads it).

    `policy.last` holds the last batch of plans, the chosen index and the timings.
    """

    def __init__(self, models: Models, config: PlannerConfig = PlannerConfig(), seed: int = 0):
        self.planner = make_planner(models, config, [seed])

    def act(self, observation) -> np.ndarray:
        return self.planner.act([observation])[0]

    def reset(self) -> None:
        self.planner.reset()

    @property
    def last(self) -> PlanRecord | None:
        return self.planner.last
