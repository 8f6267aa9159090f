"""The evaluation: a planner driven closed loop through episodes of a scenario and summarised
(`episodes`), the rollout videos with their plans drawn in (`videos`), and `safediff demo`, the
methods side by side on the same episodes (`demo`).

    from safediff.evaluation import evaluate
"""

from safediff.evaluation.episodes import EpisodeResult, evaluate, run_episodes, summarise

__all__ = ["EpisodeResult", "evaluate", "run_episodes", "summarise"]
