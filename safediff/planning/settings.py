"""The checks every settings dataclass of the planner makes (`PlannerConfig` and each method's
own), with one wording: a setting is named as records and the command line name it."""

from __future__ import annotations

import numpy as np


def as_floats(settings: object, *names: str) -> None:
    """Store these settings of a frozen dataclass as floats: s = 100 and s = 100.0 are one
    setting, in results files too."""
    for name in names:
        object.__setattr__(settings, name, float(getattr(settings, name)))


def check_limits(limits: dict[str, tuple[int, int, int]]) -> None:
    """`limits`: name -> (value, low, high), each refused outside [low, high]."""
    for name, (value, low, high) in limits.items():
        if not (low <= value <= high):
            raise ValueError(f"{name} must be in [{low}, {high}], got {value}")


def check_numbers(numbers: dict[str, tuple[float, bool, str]]) -> None:
    """`numbers`: name -> (value, whether it keeps its rule, the rule), each refused unless finite and kept."""
    for name, (value, holds, rule) in numbers.items():
        if not (np.isfinite(value) and holds):
            raise ValueError(f"{name} must be a finite number {rule}, got {value}")
