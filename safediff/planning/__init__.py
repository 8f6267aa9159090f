"""The planner: Algorithm 2 as a pipeline of stages, one module each, the safety methods, and
the sampling-based MPC baselines; which method runs what is the registry's (`methods`).

    from safediff.planning import Policy, PlannerConfig, make_planner
"""

from safediff.planning.barrier import BarrierSettings
from safediff.planning.base import BatchPlanner, PlanRecord
from safediff.planning.config import PlannerConfig
from safediff.planning.feasibility import FeasibleSettings
from safediff.planning.methods import (
    METHOD_SUMMARIES,
    METHODS,
    MPC_METHODS,
    NEEDS_DYNAMICS,
    Method,
    get_method,
    register_method,
)
from safediff.planning.mppi import MPCSettings, OracleSettings
from safediff.planning.outside import EpisodePlanner, GymnasiumPolicy, MethodWarning, load_method
from safediff.planning.planner import Planner
from safediff.planning.policy import Policy, make_planner

__all__ = [
    "BarrierSettings",
    "BatchPlanner",
    "EpisodePlanner",
    "FeasibleSettings",
    "GymnasiumPolicy",
    "MPCSettings",
    "METHODS",
    "METHOD_SUMMARIES",
    "MethodWarning",
    "MPC_METHODS",
    "Method",
    "NEEDS_DYNAMICS",
    "OracleSettings",
    "PlanRecord",
    "Planner",
    "PlannerConfig",
    "Policy",
    "get_method",
    "load_method",
    "make_planner",
    "register_method",
]
