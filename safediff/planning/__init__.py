"""The planner: Algorithm 2 as a pipeline of stages, one module each, the safety methods, and
the sampling-based MPC baselines; which method runs what is the registry's (`methods`).

    from safediff.planning import Policy, PlannerConfig, make_planner

The names below are imported at their first use: the settings and the registry import no torch, so
that the command line reads them at once, and the planner's modules are imported when asked for.
"""

from envs.imports import lazy_attributes

_HOMES = {
    "BarrierSettings": "settings",
    "FeasibleSettings": "settings",
    "MPCSettings": "settings",
    "OracleSettings": "settings",
    "SamplerSettings": "settings",
    "PlannerConfig": "config",
    "METHOD_SUMMARIES": "methods",
    "METHODS": "methods",
    "NEEDS_DYNAMICS": "methods",
    "WITHOUT_DIFFUSION": "methods",
    "Method": "methods",
    "MethodWarning": "methods",
    "get_method": "methods",
    "load_method": "methods",
    "register_method": "methods",
    "BatchPlanner": "base",
    "PlanRecord": "base",
    "EpisodePlanner": "outside",
    "GymnasiumPolicy": "outside",
    "Planner": "planner",
    "Policy": "policy",
    "make_planner": "policy",
}

__all__ = sorted(_HOMES)
__getattr__ = lazy_attributes("safediff.planning", _HOMES)
