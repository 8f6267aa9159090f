"""The oracle's cost-to-go: the length of the shortest path to the goal around the static obstacles.

A straight-line distance to the goal stalls a sampling planner behind an obstacle (every short
sample ends farther from the goal than where it stands). `DistanceField` is instead the length
of the shortest path that keeps out of the static obstacles enlarged by the robot's radius and
the safety margin, on a grid over the arena, computed once per episode and looked up
bilinearly:

- a grid point that sees the goal (the segment to it crosses no enlarged obstacle) gets the
  straight-line distance, which is exact;
- every other point is relaxed from its neighbours over a 16-neighbour stencil (steps (1, 0),
  (1, 1), (2, 1) and their turns), until no value changes: a path through points hidden from the
  goal that ends on one that sees it, at most 2.7 % longer than the true one for the hidden part;
- inside an enlarged obstacle a step costs `INSIDE` times its length, so the field is finite
  everywhere (a sample that strays inside still knows the way out), and an obstacle whose
  enlargement holds the goal itself is left out (the goal is reached from inside it), or, with
  `goal_obstacles="shrunk"`, enlarged by less, so that the goal lies just outside it;
- with `edge_margin`, the band that wide along the arena's edge counts as inside too (the oracle's
  cost calls it unsafe: a way along the very edge is one no safe plan can follow).

`DistanceField.waypoint` reads the way's first straight stretch off the field: the point where it
first turns round an obstacle, as seen from a position.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from envs import ObstacleSchedule
from envs.obstacles import shape_distance
from safediff.planning.config import GOAL_OBSTACLES

CELLS = 100  # grid cells across the arena's width: 0.1 m in the paper's ±5 m arena
INSIDE = 10.0  # cost of a metre inside an enlarged obstacle, in metres outside
WAYPOINT_BATCH = 256  # grid points a waypoint's search tests at first, twice as many each time after
WAYPOINT_PROGRESS = 0.05  # m a waypoint may add to the way for each metre it is nearer the goal
SHRUNK_SHARE = 0.95  # a shrunk obstacle's enlargement, as a share of the room the goal leaves
# the 16 steps (1, 0), (1, 1), (2, 1), (1, 2) and their turns: no two along one direction
STENCIL = np.array([(a, b) for a in range(-2, 3) for b in range(-2, 3) if np.gcd(a, b) == 1])


@dataclass(frozen=True)
class DistanceField:
    """Shortest-path lengths to a goal on a grid over the square arena [-arena, arena]^2, in m."""

    values: np.ndarray  # (G, G): the grid point (i, j) is at (-arena + i cell, -arena + j cell)
    arena: float
    cell: float
    goal: np.ndarray  # (2,) m
    # the enlarged static obstacles the way keeps out of: centres (M, 2), half sizes (M, 2), boxes (M,)
    shapes: tuple[np.ndarray, np.ndarray, np.ndarray]
    inside: np.ndarray  # (G, G) grid points inside an enlarged obstacle or the edge's band

    @classmethod
    def around(
        cls,
        goal: np.ndarray,
        schedule: ObstacleSchedule,
        inflation: float,
        arena: float,
        cells: int = CELLS,
        goal_obstacles: str = "dropped",
        edge_margin: float = 0.0,
        inside_cost: float = INSIDE,
    ) -> DistanceField:
        """The field to `goal` around the static obstacles of `schedule`, each enlarged by `inflation` (m).
        An obstacle whose enlargement holds the goal is `goal_obstacles`: "dropped" (the way to the goal
        runs straight through it), or "shrunk", enlarged by less, so that the goal lies just outside it
        (the way runs around it, as a robot must go that cannot pass through it; dropped only where the
        goal lies in the obstacle itself). `edge_margin` (m) keeps the way that far inside the arena's
        edge, as if the band along the edge were an obstacle (by the same rule where it holds the goal)."""
        if goal_obstacles not in GOAL_OBSTACLES:
            raise ValueError(f"unknown goal_obstacles {goal_obstacles!r}; valid: {list(GOAL_OBSTACLES)}")
        goal = np.asarray(goal, dtype=np.float64)
        points = _grid(cells + 1, arena)
        axis = points[:, 0, 0]
        static = ~schedule.moving
        centers, sizes, is_box = schedule.centers[static], schedule.sizes[static], schedule.is_box[static]
        offset = goal - centers
        holds_goal = shape_distance(offset, sizes + inflation, is_box) < 0
        kept, enlarged = ~holds_goal, np.full(len(sizes), inflation)
        if goal_obstacles == "shrunk":
            # the largest enlargement that leaves the goal outside: a box grows by as much along each axis
            room = np.where(is_box, (np.abs(offset) - sizes).max(axis=-1), shape_distance(offset, sizes, is_box))
            kept |= room > 0
            enlarged = np.where(holds_goal, SHRUNK_SHARE * room, inflation)
        centers, half, is_box = centers[kept], (sizes + enlarged[:, None])[kept], is_box[kept]
        room = arena - np.abs(goal).max()  # how far inside the edge the goal lies
        band = edge_margin if room >= edge_margin else 0.0 if goal_obstacles == "dropped" else SHRUNK_SHARE * room
        edge = (np.abs(points) > arena - band).any(axis=-1)
        inside = edge | (shape_distance(points[:, :, None] - centers, half, is_box) < 0).any(axis=-1)
        sees = ~edge & ~_crosses(points, goal, centers, half, is_box)
        values = np.where(sees, np.linalg.norm(points - goal, axis=-1), np.inf)
        values = _relaxed(values, np.where(inside, inside_cost, 1.0), axis[1] - axis[0], inside_cost)
        return cls(values, float(arena), axis[1] - axis[0], goal, (centers, half, is_box), inside)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """The field at `points` (..., 2), bilinear between grid points; outside the arena, at its edge."""
        return bilinear(self.values[None], np.asarray(points)[None], self.arena, self.cell)[0]

    def waypoint(self, position: np.ndarray) -> np.ndarray:
        """The point `position` (2,) aims at: the goal itself where it is in sight, else the corner the
        shortest way to the goal first turns round. That is the grid point in sight and outside the
        obstacles with the shortest way through it (the straight line to it, then the field), each metre
        nearer the goal taking `WAYPOINT_PROGRESS` m off: the grid's error leaves the way's first straight
        stretch of near-equal lengths, and this picks its far end. In sight: the straight line misses
        the obstacles shrunk by a cell (the grid's way cuts their corners by up to that), but for those
        that hold `position` (a robot inside the margin sees its way out). The points are tried in order
        of their way, a batch at a time, so that only those before the first in sight are tested."""
        position = np.asarray(position, dtype=np.float64)
        centers, half, is_box = self.shapes
        half = np.maximum(half - self.cell, 0.0)
        outside = shape_distance(position - centers, half, is_box) >= 0
        sight = (centers[outside], half[outside], is_box[outside])
        if not _crosses(position, self.goal, *sight):
            return self.goal
        points = _grid(self.values.shape[0], self.arena).reshape(-1, 2)
        way = np.linalg.norm(points - position, axis=-1) + (1 + WAYPOINT_PROGRESS) * self.values.ravel()
        order = np.argsort(np.where(self.inside.ravel(), np.inf, way), kind="stable")[: (~self.inside).sum()]
        start, batch = 0, WAYPOINT_BATCH
        while start < len(order):
            tried = order[start : start + batch]
            seen = ~_crosses(points[tried], position, *sight)
            if seen.any():
                return points[tried[seen.argmax()]].copy()  # not a view of the shared grid
            start, batch = start + batch, 2 * batch
        return self.goal


def bilinear(values: np.ndarray, points: np.ndarray, arena: float, cell: float) -> np.ndarray:
    """E fields of one grid at once: field e of `values` (E, G, G) at its `points` (E, ..., 2), bilinear
    between grid points; outside the arena, at its edge. In float64 (`bilinear_torch`'s arithmetic)."""
    found = bilinear_torch(
        torch.as_tensor(np.asarray(values, dtype=np.float64)),
        torch.as_tensor(np.asarray(points, dtype=np.float64)),
        arena,
        cell,
    )
    return found.numpy()


def bilinear_torch(values: torch.Tensor, points: torch.Tensor, arena: float, cell: float) -> torch.Tensor:
    """`bilinear` on tensors, differentiable in `points` (E, ..., 2): the guidance climbs the field."""
    last = values.shape[1] - 1
    scaled = ((points + arena) / cell).clamp(0, last)
    low = scaled.detach().floor().clamp(max=last - 1).long()
    u, v = (scaled - low).unbind(-1)
    i, j = low.unbind(-1)
    e = torch.arange(len(values), device=values.device).reshape((-1,) + (1,) * (i.ndim - 1))
    f = values
    return (1 - u) * ((1 - v) * f[e, i, j] + v * f[e, i, j + 1]) + u * (
        (1 - v) * f[e, i + 1, j] + v * f[e, i + 1, j + 1]
    )


@functools.cache
def _grid(size: int, arena: float) -> np.ndarray:
    """(size, size, 2) the grid's points over [-arena, arena]^2, point (i, j) at (-arena + i cell, -arena + j cell)."""
    axis = np.linspace(-arena, arena, size)
    points = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1)
    points.flags.writeable = False
    return points


def _crosses(
    points: np.ndarray, goal: np.ndarray, centers: np.ndarray, half: np.ndarray, is_box: np.ndarray
) -> np.ndarray:
    """Whether the segment from each point (..., 2) to `goal` enters any of the shapes."""
    if not len(centers):
        return np.zeros(points.shape[:-1], dtype=bool)
    start = points[..., None, :] - centers  # (..., M, 2), relative to each shape
    direction = goal - points[..., None, :]
    # a circle: the point of the segment nearest its centre is inside
    length = np.maximum((direction**2).sum(-1), 1e-300)
    t = np.clip(-(start * direction).sum(-1) / length, 0.0, 1.0)
    circle = np.linalg.norm(start + t[..., None] * direction, axis=-1) < half[..., 0]
    # a box: the segment's parameter ranges inside each slab overlap (Kay and Kajiya's slabs)
    with np.errstate(divide="ignore", invalid="ignore"):
        near, far = (-half - start) / direction, (half - start) / direction
    parallel = direction == 0
    inside_slab = np.abs(start) < half
    enter = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(near, far)).max(-1)
    leave = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(near, far)).min(-1)
    box = (enter < leave) & (leave > 0) & (enter < 1)
    return np.where(is_box, box, circle).any(axis=-1)


def _relaxed(values: np.ndarray, weight: np.ndarray, cell: float, beyond: float) -> np.ndarray:
    """`values` lowered through the stencil's steps until none lowers any, a step costing its
    length times the mean weight of its two ends; a point beyond the grid weighs `beyond`."""
    size, pad = values.shape[0], int(np.abs(STENCIL).max())
    padded = np.full((size + 2 * pad, size + 2 * pad), np.inf)
    weights = np.full_like(padded, beyond)
    weights[pad:-pad, pad:-pad] = weight
    lengths = cell * np.linalg.norm(STENCIL, axis=1)
    while True:
        before = values
        for (dx, dy), length in zip(STENCIL, lengths):  # each step from the values the last one left
            padded[pad:-pad, pad:-pad] = values
            rows, cols = slice(pad + dx, pad + dx + size), slice(pad + dy, pad + dy + size)
            values = np.minimum(values, padded[rows, cols] + length * (weight + weights[rows, cols]) / 2)
        if np.array_equal(values, before):
            return values
