"""The planner: Algorithm 2 as a pipeline of stages, one module each, and the safety methods.

    from safediff.planning import Planner, PlannerConfig, Policy
"""

from safediff.planning.config import METHODS, PlannerConfig
from safediff.planning.planner import Planner, PlanRecord, Policy

__all__ = ["METHODS", "PlanRecord", "Planner", "PlannerConfig", "Policy"]
