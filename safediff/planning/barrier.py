"""The `cbf` method's stage: SafeDiffuser's robust-safe diffuser (Xiao et al. 2023) on our models.

SafeDiffuser treats denoising as a dynamical system in diffusion time, x' = x + u, and keeps
every planned position inside the safe set with a control barrier function: b(p) >= 0 is
the signed distance of a position to an enlarged region, and each denoising update u of a
position is replaced by the nearest update that satisfies the barrier condition
grad b(p) . u >= -gamma b(p) for every region, a small QP per position, solved exactly for all
positions at once. Since a signed distance to a convex region is convex, the condition gives
b(p') >= (1 - gamma) b(p): a safe position stays safe through every level, and with gamma = 1
one leaving a region is out of it after one update. Unlike the paper's projection, which
moves the sampled positions, the barrier acts on the update and leaves the diffusion model's
step where it is already safe. Velocities are not moved, as in SafeDiffuser (moving them along,
as the projection does, and the barrier in the last 3 levels only did no better:
docs/lab-notes.md). The positions it could not make safe flag their plans.
"""

from __future__ import annotations


import torch

from safediff.planning.projection import ProjectPositions
from safediff.planning.regions import OUTSIDE, distance_gradient, signed_distance
from safediff.planning.step import ControlStep, StageResult, steps_before
from safediff.planning.settings import BarrierSettings


TOLERANCE = 1e-6  # m by which a candidate update may miss a barrier condition (rounding)


class BarrierUpdate:
    name = "barrier"

    def __init__(self, settings: BarrierSettings, positions: ProjectPositions):
        self.settings, self.positions = settings, positions

    def active(self, level: int) -> bool:
        return True

    def __call__(self, x: torch.Tensor, before: torch.Tensor, step: ControlStep) -> StageResult:
        """Plans (E*B, H, C) whose position updates since `before` satisfy the barrier condition."""
        if step.regions is None:
            return StageResult(x, torch.zeros(step.count, step.batch, dtype=torch.bool, device=x.device))
        horizon, regions = x.shape[1], step.regions.ahead()
        shape = (step.count, step.batch, horizon, 2)
        start = self.positions.metres(before).reshape(shape)[:, :, 1:]
        metres = self.positions.metres(x).reshape(shape)
        update = metres[:, :, 1:] - start
        barrier = signed_distance(start, regions)  # (E, B, H-1, M)
        normals = distance_gradient(start, regions)  # unit vectors: |grad b| = 1
        update = self._nearest_admissible(update, normals, OUTSIDE - self.settings.barrier_rate * barrier)
        after = start + update
        inside = signed_distance(after, regions).min(dim=-1).values < 0
        metres[:, :, 1:] = after
        x = x.clone()
        x[..., self.positions.position] = (metres / self.positions.position_bound).reshape(-1, horizon, 2)
        return StageResult(x, inside.any(dim=-1), steps_before(inside))

    @staticmethod
    def _nearest_admissible(update: torch.Tensor, normals: torch.Tensor, floor: torch.Tensor) -> torch.Tensor:
        """The QP min |u - update|^2 s.t. normals_m . u >= floor_m for every region m, solved
        exactly for every position at once: in the plane its solution has at most two active
        constraints, so it is the nearest admissible one of the update itself, its projections onto
        each constraint and the corners of every pair. Only positions that violate a condition are
        solved for; where none is admissible (overlapping regions pushing both ways), the candidate
        that violates least is taken and the position's plan is flagged by the caller."""
        slack = floor - (normals * update[..., None, :]).sum(dim=-1)  # > 0 where violated; -inf for padding
        rows = (slack > 0).any(dim=-1).nonzero(as_tuple=True)
        if not rows[0].numel():
            return update
        start, normals, floor, slack = (
            update[rows],
            normals[rows],
            floor[rows],
            slack[rows],
        )  # (P, 2), (P, M, 2), (P, M), (P, M)
        projected = start[:, None] + slack.clamp(min=0).nan_to_num(0.0)[..., None] * normals  # (P, M, 2)
        i, j = torch.combinations(torch.arange(floor.shape[1], device=floor.device), 2).unbind(dim=-1)
        a, b, c = (
            normals[:, i],
            normals[:, j],
            torch.stack([floor[:, i], floor[:, j]], dim=-1),
        )  # corners: a . u = c_i, b . u = c_j
        det = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        corner = (
            torch.stack(
                [b[..., 1] * c[..., 0] - a[..., 1] * c[..., 1], a[..., 0] * c[..., 1] - b[..., 0] * c[..., 0]], dim=-1
            )
            / det[..., None]
        )
        corner = torch.where((det.abs()[..., None] > 1e-9) & torch.isfinite(corner), corner, start[:, None])
        candidates = torch.cat([start[:, None], projected, corner], dim=1)  # (P, 1 + M + M(M-1)/2, 2)
        violation = (
            (floor[:, None] - (candidates[:, :, None] * normals[:, None]).sum(dim=-1))
            .clamp(min=0)
            .nan_to_num(0.0)
            .amax(dim=-1)
        )
        distance = (candidates - start[:, None]).norm(dim=-1)
        score = torch.where(violation <= TOLERANCE, distance, 1e6 + violation)
        update = update.clone()
        update[rows] = candidates[torch.arange(len(start), device=start.device), score.argmin(dim=1)]
        return update
