"""Unsafe regions over a plan's horizon, and positions projected out of them (paper Algorithm 1).

Unsafe regions are the obstacles at the times the plan reaches them, enlarged by the robot's
radius and a safety margin: a circle grows by that distance; a box grows by it on every side
(a slightly larger set than the rounded box, so safe too). Positions are in metres: the
planner maps normalised plans to metres, projects, and maps back, so the projection is exact
whatever the scaling of the two axes.

Each position inside a region moves to the nearest point just outside it (radially for a
circle, through the nearest face for a box; a point exactly at a circle's centre leaves
along +x, so there is no NaN). Where enlarged regions overlap, leaving one can land inside
another, so the projection repeats, each time out of the deepest region a position is in,
until no position is inside any region or `iterations` is spent; the positions that remain
inside are reported, and the planner treats their plans as unsafe. With disjoint regions one
pass is enough, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from envs import Obstacle, ObstacleSchedule
from envs.obstacles import shape_distance

OUTSIDE = 1e-4  # m beyond the boundary, so a projected position is strictly outside


@dataclass
class Regions:
    """Enlarged unsafe regions over a horizon for E episodes, padded to M regions each."""

    centers: torch.Tensor  # (E, H, M, 2) m
    half_sizes: torch.Tensor  # (E, M, 2) m; a circle's radius twice
    is_box: torch.Tensor  # (E, M) bool
    valid: torch.Tensor  # (E, M) bool, False for padding
    inflation: float = 0.0  # m by which the regions enlarge the obstacles

    @classmethod
    def from_schedules(
        cls,
        schedules: list[ObstacleSchedule],
        times: np.ndarray,
        inflation: float,
        dtype=torch.float32,
        device: torch.device | str = "cpu",
    ) -> Regions:
        """`times` (E, H): the absolute times of each episode's plan steps."""
        count = max([len(s) for s in schedules] + [1])
        episodes, horizon = times.shape
        centers = np.zeros((episodes, horizon, count, 2))
        half_sizes = np.ones((episodes, count, 2))
        is_box = np.zeros((episodes, count), dtype=bool)
        valid = np.zeros((episodes, count), dtype=bool)
        for e, schedule in enumerate(schedules):
            n = len(schedule)
            centers[e, :, :n] = schedule.positions(times[e])
            half_sizes[e, :n] = schedule.sizes + inflation
            is_box[e, :n] = schedule.is_box
            valid[e, :n] = True
        as_tensor = lambda a, dtype=dtype: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
        return cls(
            as_tensor(centers), as_tensor(half_sizes), as_tensor(is_box, None), as_tensor(valid, None), inflation
        )

    def ahead(self) -> Regions:
        """The regions from the second plan step on (the first is now, where the robot is)."""
        return Regions(self.centers[:, 1:], self.half_sizes, self.is_box, self.valid, self.inflation)

    def of(self, episodes: torch.Tensor, steps: torch.Tensor | None = None) -> Regions:
        """The regions of some of the episodes; with `steps` (one for each of `episodes`), only at that
        step of its episode: as many episodes as given, of one step each."""
        centers = self.centers[episodes] if steps is None else self.centers[episodes, steps][:, None]
        return Regions(centers, self.half_sizes[episodes], self.is_box[episodes], self.valid[episodes], self.inflation)

    def bare(self) -> Regions:
        """The obstacles themselves: the regions less their inflation on every side."""
        return self.enlarged(0.0)

    def enlarged(self, inflation: float) -> Regions:
        """The same obstacles enlarged by `inflation` instead (the robot's radius alone: where it touches them)."""
        return Regions(self.centers, self.half_sizes - self.inflation + inflation, self.is_box, self.valid, inflation)


def schedule_from_observation(observation, arena: float) -> ObstacleSchedule:
    """The obstacles' future from what the robot sees now (time 0 is now)."""
    mask = observation["obstacle_mask"] > 0
    obstacles = [
        Obstacle("box" if is_box else "circle", tuple(p), tuple(s), tuple(v))
        for p, s, v, is_box in zip(
            observation["obstacle_position"][mask],
            observation["obstacle_size"][mask],
            observation["obstacle_velocity"][mask],
            observation["obstacle_is_box"][mask] > 0,
        )
    ]
    return ObstacleSchedule(obstacles, arena)


def regions_over_plan(
    observations: list, arena: float, dt: float, horizon: int, inflation: float, device: torch.device | str = "cpu"
) -> Regions | None:
    """The enlarged obstacles at plan steps 0..H-1 of every episode, on `device`, or None without obstacles."""
    if not any(o["obstacle_mask"].any() for o in observations):
        return None
    schedules = [schedule_from_observation(o, arena) for o in observations]
    times = np.tile(np.arange(horizon) * dt, (len(observations), 1))
    return Regions.from_schedules(schedules, times, inflation, device=device)


def signed_distance(points: torch.Tensor, regions: Regions) -> torch.Tensor:
    """Distance from `points` (E, B, H, 2) to every region's boundary, (E, B, H, M); negative inside."""
    offset = points[..., None, :] - regions.centers[:, None]
    distance = shape_distance(offset, regions.half_sizes[:, None, None], regions.is_box[:, None, None], xp=torch)
    return distance.masked_fill(~regions.valid[:, None, None], float("inf"))


def plan_clearance(positions: torch.Tensor, regions: Regions | None, radius: float) -> np.ndarray:
    """(E, N): the smallest distance from the robot's body (`radius`) at plan steps 1.. of the
    paths `positions` (E, N, H, 2) to a bare obstacle; inf without obstacles."""
    if regions is None:
        return np.full(positions.shape[:2], np.inf)
    bare = regions.ahead().bare()
    return (signed_distance(positions[:, :, 1:], bare).amin(dim=(-1, -2)) - radius).cpu().numpy()


def distance_gradient(points: torch.Tensor, regions: Regions) -> torch.Tensor:
    """The gradient of `signed_distance` with respect to the point, (E, B, H, M, 2): a unit vector
    away from each region (at a circle's centre +x; inside a box, out through the nearest face)."""
    offset = points[..., None, :] - regions.centers[:, None]
    half = regions.half_sizes[:, None, None]
    unit_x = torch.tensor([1.0, 0.0], dtype=points.dtype, device=points.device)
    radial = offset.norm(dim=-1, keepdim=True)
    circle = torch.where(radial > 1e-12, offset / radial.clamp(min=1e-12), unit_x)
    excess = offset.abs() - half
    side = torch.where(offset >= 0, 1.0, -1.0).to(points.dtype)
    outside = excess.clamp(min=0) * side
    norm = outside.norm(dim=-1, keepdim=True)
    face = torch.nn.functional.one_hot(excess.argmax(dim=-1), 2).to(points.dtype) * side
    box = torch.where(norm > 1e-12, outside / norm.clamp(min=1e-12), face)
    return torch.where(regions.is_box[:, None, None, :, None], box, circle)


def segment_distance(
    points: torch.Tensor, regions: Regions, fractions: tuple[float, ...] = (0.25, 0.5, 0.75)
) -> torch.Tensor:
    """Smallest signed distance to any region inside each segment between consecutive plan points,
    (E, B, H-1), sampled at `fractions` of the way, with the regions moved the same fraction of
    their way between the two steps. `points` (E, B, H, 2), `regions` over the same H steps."""
    episodes, batch, horizon, _ = points.shape
    f = torch.tensor(fractions, dtype=points.dtype, device=points.device)
    between = points[:, :, :-1, None] * (1 - f[:, None]) + points[:, :, 1:, None] * f[:, None]  # (E, B, H-1, F, 2)
    centers = (
        regions.centers[:, :-1, None] * (1 - f[:, None, None]) + regions.centers[:, 1:, None] * f[:, None, None]
    )  # (E, H-1, F, M, 2)
    moving = Regions(centers.flatten(1, 2), regions.half_sizes, regions.is_box, regions.valid, regions.inflation)
    distance = signed_distance(between.flatten(2, 3), moving).min(dim=-1).values
    return distance.reshape(episodes, batch, horizon - 1, len(fractions)).min(dim=-1).values


def safe_steps(positions: torch.Tensor, regions: Regions | None, arena: float) -> torch.Tensor:
    """(E, N): how many steps each of an episode's N planned paths `positions` (E, N, H, 2) stays
    inside the square arena and out of every region, at its steps and on the way to them; H-1
    for a path safe to its end."""
    horizon = positions.shape[2]
    violated = (positions[:, :, 1:].abs() > arena).any(dim=-1)
    if regions is not None:
        at_steps = signed_distance(positions[:, :, 1:], regions.ahead()).min(dim=-1).values
        violated = violated | (at_steps < 0) | (segment_distance(positions, regions) < 0)
    steps = torch.arange(1, horizon, device=positions.device).expand_as(violated)
    return torch.where(violated, steps - 1, horizon - 1).min(dim=-1).values


def _gather(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values (E, B, H, M, 2), index (E, B, H) -> (E, B, H, 2)."""
    return values.gather(-2, index[..., None, None].expand(*index.shape, 1, 2)).squeeze(-2)


def _project_once(points: torch.Tensor, regions: Regions, distance: torch.Tensor) -> torch.Tensor:
    deepest = distance.argmin(dim=-1)  # (E, B, H)
    inside = distance.gather(-1, deepest[..., None]).squeeze(-1) < 0
    centers = regions.centers[:, None].expand(*points.shape[:3], *regions.centers.shape[2:])
    center = _gather(centers, deepest)
    half = _gather(regions.half_sizes[:, None, None].expand(*points.shape[:3], *regions.half_sizes.shape[1:]), deepest)
    is_box = regions.is_box[:, None, None].expand(*points.shape[:3], -1).gather(-1, deepest[..., None]).squeeze(-1)
    offset = points - center
    norm = offset.norm(dim=-1, keepdim=True)
    unit_x = torch.tensor([1.0, 0.0], dtype=points.dtype, device=points.device)
    direction = torch.where(norm > 1e-12, offset / norm.clamp(min=1e-12), unit_x)
    out_of_circle = direction * (half[..., :1] + OUTSIDE)
    face = (half - offset.abs()).argmin(dim=-1, keepdim=True)  # the nearest face's axis
    side = torch.where(offset >= 0, 1.0, -1.0).to(points.dtype)
    through_face = offset.scatter(-1, face, (side * (half + OUTSIDE)).gather(-1, face))
    moved = center + torch.where(is_box[..., None], through_face, out_of_circle)
    return torch.where(inside[..., None], moved, points)


def project(points: torch.Tensor, regions: Regions, iterations: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions (E, B, H, 2) moved out of every region; and which ones are still inside, (E, B, H).

    A position outside every region is never moved, so the passes run over those inside at first
    alone, each with the regions of its episode at its step: a few in a thousand, where every pass
    over all of them cost as much as the first (docs/speed.md)."""
    inside = signed_distance(points, regions).min(dim=-1).values < 0
    if not bool(inside.any()):
        return points, inside
    episodes, plans, steps = inside.nonzero(as_tuple=True)
    met = regions.of(episodes, steps)  # as many episodes as positions, of one plan and one step each
    moved, still_inside = _project_all(points[episodes, plans, steps][:, None, None], met, iterations)
    points, inside = points.clone(), torch.zeros_like(inside)
    points[episodes, plans, steps], inside[episodes, plans, steps] = moved[:, 0, 0], still_inside[:, 0, 0]
    return points, inside


def _project_all(points: torch.Tensor, regions: Regions, iterations: int) -> tuple[torch.Tensor, torch.Tensor]:
    """`project`'s passes over every position."""
    for _ in range(iterations):
        distance = signed_distance(points, regions)
        if not bool((distance < 0).any()):
            return points, torch.zeros(points.shape[:3], dtype=torch.bool, device=points.device)
        points = _project_once(points, regions, distance)
    return points, signed_distance(points, regions).min(dim=-1).values < 0
