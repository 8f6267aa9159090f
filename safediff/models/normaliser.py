"""Maps states and actions to [-1, 1] from the robot's bounds (`RobotSpec.state_bounds`,
`RobotSpec.actions`), not from data.

Bounds-based scaling means every dataset and checkpoint of a robot agrees on the mapping;
sin and cos entries have bound 1 and pass through unchanged. Actions are scaled in the action
set's own coordinates (`ActionSet`: rotated = A a, then [low, high] -> [-1, 1] per row), so the
quadrotor's networks read and write total thrust and thrust difference, each over its whole
range, rather than two rotor thrusts whose feasible difference is 4 % of their box. It travels
with every checkpoint.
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
    action_low: np.ndarray  # in the action coordinates `action_matrix @ a`
    action_high: np.ndarray
    action_matrix: np.ndarray | None = None  # None: the identity (per-coordinate boxes, as checkpoints before it had)

    def __post_init__(self) -> None:
        matrix = (
            np.eye(self.action_low.size)
            if self.action_matrix is None
            else np.asarray(self.action_matrix, dtype=np.float64)
        )
        object.__setattr__(self, "action_matrix", matrix)
        object.__setattr__(self, "_action_inverse", np.linalg.inv(matrix))

    @classmethod
    def for_robot(cls, robot: RobotSpec) -> Normaliser:
        return cls(*robot.state_bounds, robot.actions.low, robot.actions.high, robot.actions.matrix)

    def _affine(self, which: str, like) -> tuple:
        """Centre, half-width, matrix and inverse of `which`'s scaling, as numpy or torch like `like`."""
        if which == "state":
            low, high, matrix, inverse = self.state_low, self.state_high, None, None
        else:
            low, high, matrix, inverse = self.action_low, self.action_high, self.action_matrix, self._action_inverse
        values = ((high + low) / 2, (high - low) / 2, matrix, inverse)
        if isinstance(like, torch.Tensor):
            return tuple(
                None if v is None else torch.as_tensor(v, dtype=like.dtype, device=like.device) for v in values
            )
        return values

    def normalise(self, values, which: str):
        """`which` is "state" or "action"; works on numpy arrays and torch tensors of any batch shape."""
        centre, half, matrix, _ = self._affine(which, values)
        return ((values if matrix is None else values @ matrix.T) - centre) / half

    def unnormalise(self, values, which: str):
        centre, half, _, inverse = self._affine(which, values)
        physical = values * half + centre
        return physical if inverse is None else physical @ inverse.T

    _FIELDS = ("state_low", "state_high", "action_low", "action_high", "action_matrix")

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in self._FIELDS}

    @classmethod
    def from_dict(cls, entry: dict) -> Normaliser:
        return cls(**{k: np.asarray(v, dtype=np.float64) for k, v in entry.items()})

    def matches(self, other: Normaliser, which: tuple[str, ...] = ("state", "action")) -> bool:
        """Whether both scale `which` ("state", "action") alike."""
        return all(np.allclose(getattr(self, k), getattr(other, k)) for k in self._FIELDS if k.split("_")[0] in which)
