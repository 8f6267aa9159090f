"""Maps states and actions to [-1, 1] from the robot's bounds (PROTOCOL.md), not from data.

Bounds-based scaling means every dataset and checkpoint of a robot agrees on the mapping;
sin and cos entries have bound 1 and pass through unchanged. It travels with every checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from envs import RobotSpec


@dataclass(frozen=True, eq=False)
class Normaliser:
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray

    @classmethod
    def for_robot(cls, robot: RobotSpec) -> Normaliser:
        return cls(*robot.state_bounds, *robot.action_bounds)

    def _affine(self, which: str, like) -> tuple:
        low, high = (self.state_low, self.state_high) if which == "state" else (self.action_low, self.action_high)
        centre, half = (high + low) / 2, (high - low) / 2
        if isinstance(like, torch.Tensor):
            return torch.as_tensor(centre, dtype=like.dtype, device=like.device), torch.as_tensor(half, dtype=like.dtype, device=like.device)
        return centre, half

    def normalise(self, values, which: str):
        """`which` is "state" or "action"; works on numpy arrays and torch tensors of any batch shape."""
        centre, half = self._affine(which, values)
        return (values - centre) / half

    def unnormalise(self, values, which: str):
        centre, half = self._affine(which, values)
        return values * half + centre

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("state_low", "state_high", "action_low", "action_high")}

    @classmethod
    def from_dict(cls, entry: dict) -> Normaliser:
        return cls(**{k: np.asarray(v, dtype=np.float64) for k, v in entry.items()})

    def matches(self, other: Normaliser) -> bool:
        return all(np.allclose(getattr(self, k), getattr(other, k)) for k in ("state_low", "state_high", "action_low", "action_high"))
