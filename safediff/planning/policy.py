"""Which planner runs a method, and one episode's planner for use from Python."""

from __future__ import annotations

import numpy as np

from safediff.checkpoint import Models
from safediff.planning.config import MPC_METHODS, PlannerConfig
from safediff.planning.mppi import SampledMPC, make_mpc
from safediff.planning.planner import Planner, PlanRecord


def make_planner(models: Models, config: PlannerConfig, seeds: list[int]) -> Planner | SampledMPC:
    """The diffusion planner, or for `mppi` and `oracle` the sampling-based MPC; both plan many episodes at once."""
    return make_mpc(models, config, seeds) if config.method in MPC_METHODS else Planner(models, config, seeds)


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
