"""Maps states and actions to [-1, 1] from the robot's bounds (PROTOCOL.md), not from data.

Bounds-based scaling means every dataset and checkpoint of a robot agrees on the mapping;
sin and cos entries have bound 1 and pass through unchanged. Actions are scaled in the
coordinates of the robot's action set (`envs.ActionSet`: low <= A a <= high), where the
feasible set is exactly [-1, 1]^n: for the quadrotor those are total thrust and thrust
difference, so the narrow feasible difference (+-0.01 m g) spans the whole range instead of
+-0.04 of a per-rotor range. For a box (A = I) this is the usual per-axis scaling. The
normaliser travels with every checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from envs import RobotSpec


@dataclass(frozen=True, eq=False)
class Normaliser:
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray  # in the action set's coordinates A a
    action_high: np.ndarray
    action_matrix: np.ndarray = field(default=None)  # A; None: the identity (checkpoints made before it existed)

    def __post_init__(self) -> None:
        matrix = np.eye(len(self.action_low)) if self.action_matrix is None else np.asarray(self.action_matrix, dtype=np.float64)
        object.__setattr__(self, "action_matrix", matrix)

    @classmethod
    def for_robot(cls, robot: RobotSpec) -> Normaliser:
        actions = robot.actions
        return cls(*robot.state_bounds, actions.low, actions.high, actions.matrix)

    def _affine(self, which: str, like) -> tuple:
        low, high = (self.state_low, self.state_high) if which == "state" else (self.action_low, self.action_high)
        centre, half = (high + low) / 2, (high - low) / 2
        if isinstance(like, torch.Tensor):
            return torch.as_tensor(centre, dtype=like.dtype, device=like.device), torch.as_tensor(half, dtype=like.dtype, device=like.device)
        return centre, half

    def _rotation(self, inverse: bool, like):
        matrix = np.linalg.inv(self.action_matrix) if inverse else self.action_matrix
        return torch.as_tensor(matrix.T, dtype=like.dtype, device=like.device) if isinstance(like, torch.Tensor) else matrix.T

    def normalise(self, values, which: str):
        """`which` is "state" or "action"; works on numpy arrays and torch tensors of any batch shape."""
        if which == "action":
            values = values @ self._rotation(False, values)
        centre, half = self._affine(which, values)
        return (values - centre) / half

    def unnormalise(self, values, which: str):
        centre, half = self._affine(which, values)
        values = values * half + centre
        return values @ self._rotation(True, values) if which == "action" else values

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("state_low", "state_high", "action_low", "action_high", "action_matrix")}

    @classmethod
    def from_dict(cls, entry: dict) -> Normaliser:
        return cls(**{k: np.asarray(v, dtype=np.float64) for k, v in entry.items()})

    def matches(self, other: Normaliser) -> bool:
        return all(np.allclose(getattr(self, k), getattr(other, k)) for k in ("state_low", "state_high", "action_low", "action_high", "action_matrix"))
