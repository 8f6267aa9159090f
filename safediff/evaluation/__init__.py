"""The evaluation: a planner driven closed loop through episodes of a scenario and summarised
(`episodes`), the rollout videos with their plans drawn in (`videos`), and `safediff demo`, the
methods side by side on the same episodes (`demo`, its settings in `config`).

    from safediff.evaluation import evaluate

The names below are imported at their first use: the command line's --help reads the demo's settings
without importing torch.
"""

from envs.imports import lazy_attributes

_HOMES = {name: "episodes" for name in ("EpisodeResult", "evaluate", "run_episodes", "summarise")}
__all__ = sorted(_HOMES)
__getattr__ = lazy_attributes("safediff.evaluation", _HOMES)
