"""The planner: Algorithm 2 as a pipeline of stages, one module each, the safety methods, and
the sampling-based MPC baselines.

    from safediff.planning import Policy, PlannerConfig, make_planner
"""

from safediff.planning.config import METHODS, MPC_METHODS, NEEDS_DYNAMICS, PlannerConfig
from safediff.planning.planner import Planner, PlanRecord
from safediff.planning.policy import Policy, make_planner

__all__ = [
    "METHODS",
    "MPC_METHODS",
    "NEEDS_DYNAMICS",
    "PlanRecord",
    "Planner",
    "PlannerConfig",
    "Policy",
    "make_planner",
]
