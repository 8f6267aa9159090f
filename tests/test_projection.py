"""Projection out of unsafe regions: properties over random plans and obstacles."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from envs import Obstacle, ObstacleSchedule
from safediff.planning.regions import Regions, project, signed_distance


@st.composite
def scenes(draw, disjoint: bool):
    count = draw(st.integers(1, 6))
    obstacles = []
    for i in range(count):
        shape = draw(st.sampled_from(["circle", "box"]))
        size = draw(st.tuples(st.floats(0.05, 0.6), st.floats(0.05, 0.6)))
        size = size if shape == "box" else (size[0], size[0])
        if disjoint:  # a grid of 2.5 m cells keeps enlarged regions apart
            center = (-3.75 + 2.5 * (i % 4), -3.75 + 2.5 * (i // 4))
        else:
            center = draw(st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
        # Disjoint scenes move slowly enough (at most 0.12 m over the horizon) to stay disjoint.
        speeds = [(0.0, 0.0), (0.1, -0.05)] if disjoint else [(0.0, 0.0), (1.0, -0.5), (-2.0, 2.0)]
        velocity = draw(st.sampled_from(speeds))
        obstacles.append(Obstacle(shape, center, size, velocity))
    schedule = ObstacleSchedule(obstacles)
    horizon = draw(st.integers(2, 12))
    inflation = draw(st.floats(0.0, 0.5))
    seed = draw(st.integers(0, 2**16))
    return schedule, horizon, inflation, seed


def _points(seed: int, horizon: int, schedule: ObstacleSchedule, inflation: float) -> torch.Tensor:
    random = np.random.default_rng(seed)
    points = random.uniform(-5, 5, size=(2, 8, horizon, 2))
    # Put some points exactly at centres, the case that is NaN for a naive projection.
    points[0, 0] = schedule.positions(0.1 * np.arange(horizon))[:, 0]
    return torch.as_tensor(points, dtype=torch.float64)


def _regions(schedule, horizon, inflation):
    times = np.tile(0.1 * np.arange(horizon), (2, 1))
    return Regions.from_schedules([schedule, schedule], times, inflation, dtype=torch.float64)


@settings(max_examples=60, deadline=None)
@given(scenes(disjoint=True))
def test_disjoint_regions_leave_no_position_inside(scene):
    schedule, horizon, inflation, seed = scene
    regions = _regions(schedule, horizon, inflation)
    projected, inside = project(_points(seed, horizon, schedule, inflation), regions)
    assert not torch.isnan(projected).any()
    assert not inside.any()
    assert (signed_distance(projected, regions) >= 0).all()


@settings(max_examples=60, deadline=None)
@given(scenes(disjoint=False))
def test_overlapping_regions_leave_nothing_unreported_inside(scene):
    schedule, horizon, inflation, seed = scene
    regions = _regions(schedule, horizon, inflation)
    projected, inside = project(_points(seed, horizon, schedule, inflation), regions)
    assert not torch.isnan(projected).any()
    still_inside = signed_distance(projected, regions).min(dim=-1).values < 0
    assert torch.equal(still_inside, inside)


@settings(max_examples=60, deadline=None)
@given(scenes(disjoint=False))
def test_a_safe_plan_is_left_unchanged(scene):
    schedule, horizon, inflation, seed = scene
    regions = _regions(schedule, horizon, inflation)
    points = _points(seed, horizon, schedule, inflation)
    outside = signed_distance(points, regions).min(dim=-1).values >= 0
    projected, _ = project(points, regions)
    assert torch.equal(projected[outside], points[outside])


def test_projection_moves_to_the_nearest_boundary():
    schedule = ObstacleSchedule([Obstacle.circle((0.0, 0.0), 1.0), Obstacle.box((3.0, 0.0), (0.5, 1.0))])
    regions = Regions.from_schedules([schedule], np.zeros((1, 1)), 0.0, dtype=torch.float64)
    points = torch.tensor([[[[0.5, 0.0]], [[0.0, 0.0]], [[3.3, 0.1]]]], dtype=torch.float64)
    projected, inside = project(points, regions)
    torch.testing.assert_close(
        projected[0, :, 0], torch.tensor([[1.0001, 0.0], [1.0001, 0.0], [3.5001, 0.1]], dtype=torch.float64)
    )
    assert not inside.any()


def test_moving_obstacles_are_avoided_where_they_will_be():
    schedule = ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5, velocity=(1.0, 0.0))])
    regions = Regions.from_schedules([schedule], 0.1 * np.arange(11)[None], 0.1, dtype=torch.float64)
    still = torch.zeros(1, 1, 11, 2, dtype=torch.float64) + torch.tensor([1.0, 0.0], dtype=torch.float64)
    projected, _ = project(still, regions)
    moved = (projected - still).norm(dim=-1)[0, 0]
    assert moved[0] == 0  # at t = 0 the obstacle's edge (0.6 m inflated) is 0.4 m away
    assert moved[10] > 0  # at t = 1 s it is centred on the point


@settings(max_examples=40, deadline=None)
@given(scenes(disjoint=False))
def test_each_position_is_projected_as_it_is_alone(scene):
    """The passes run over the positions inside a region only: each position ends where it ends
    projected by itself, bit for bit, whatever else is planned beside it."""
    schedule, horizon, inflation, seed = scene
    regions = _regions(schedule, horizon, inflation)
    points = _points(seed, horizon, schedule, inflation)
    projected, inside = project(points, regions)
    for e, b, h in [(0, 0, horizon - 1), (1, 3, 1), (0, 5, horizon // 2)]:
        one = Regions(
            regions.centers[e : e + 1, h : h + 1],
            *(r[e : e + 1] for r in (regions.half_sizes, regions.is_box, regions.valid)),
        )
        alone, alone_inside = project(points[e : e + 1, b : b + 1, h : h + 1], one)
        assert torch.equal(alone[0, 0, 0], projected[e, b, h]) and bool(alone_inside) == bool(inside[e, b, h])
