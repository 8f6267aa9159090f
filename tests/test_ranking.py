"""The plans' ranking by cost-to-go: around the observed static obstacles, one field per episode,
the same batched as alone, and what the planner selects by."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import envs
from envs import Obstacle, ObstacleSchedule
from safediff.models.normaliser import Normaliser
from safediff.planning import Planner, PlannerConfig
from safediff.planning.cost_to_go import INSIDE, DistanceField, bilinear
from safediff.planning.guidance import CostToGoValue
from safediff.planning.ranking import CostToGoRanking
from safediff.planning.regions import schedule_from_observation
from safediff.planning.step import ControlStep

ROBOT = envs.ROBOTS["point_mass"]
NORMALISER = Normaliser.for_robot(ROBOT)
INFLATION = ROBOT.radius + PlannerConfig().margin
WALL = Obstacle.box((0.0, 0.0), (0.3, 2.0))  # between x = -3 and the goal at x = 3
# The plans hold their positions in float32: each is off by at most float32's rounding of the largest
# position bound, and the field climbs at most INSIDE m a metre (inside an enlarged obstacle).
FIELD_ROUNDING = float(np.finfo(np.float32).eps * max(ROBOT.state[i].bound for i in ROBOT.position_indices)) * INSIDE


def _observation(goal, obstacles: list[Obstacle]) -> dict:
    return {
        "goal": np.asarray(goal, dtype=np.float64),
        "obstacle_position": np.array([o.center for o in obstacles]),
        "obstacle_velocity": np.array([o.velocity for o in obstacles]),
        "obstacle_size": np.array([o.size for o in obstacles]),
        "obstacle_is_box": np.array([o.shape == "box" for o in obstacles], dtype=float),
        "obstacle_mask": np.ones(len(obstacles)),
    }


def _plans(paths: np.ndarray) -> torch.Tensor:
    """Normalised plans (N, H, 4) at rest along `paths` (N, H, 2)."""
    states = np.zeros(paths.shape[:-1] + (ROBOT.state_dim,))
    states[..., list(ROBOT.position_indices)] = paths
    return torch.as_tensor(NORMALISER.normalise(states, "state"), dtype=torch.float32)


def _step(episodes: list[int], batch: int) -> ControlStep:
    rows = len(episodes) * batch
    return ControlStep(episodes, batch, torch.zeros(rows, ROBOT.state_dim), torch.zeros(rows, 2), None)


def test_a_plan_that_heads_around_the_wall_outranks_one_as_near_the_goal_behind_it():
    """Both plans end 2.5 m from the goal in a straight line; only the one beside the wall's end has a
    way to it that is not 2 m longer."""
    goal, horizon = np.array([3.0, 0.0]), 6
    behind = np.linspace([-2.0, 0.0], [-0.5, 0.0], horizon)  # ends against the wall's middle
    around = np.linspace([-2.0, 0.0], [3.0 - 2.5 * 0.6, 2.5 * 0.8], horizon)  # ends 2.5 m off, past its end
    ranking = CostToGoRanking(ROBOT, NORMALISER, INFLATION, 1)
    scores = ranking(_plans(np.stack([behind, around])), _step([0], 2), [_observation(goal, [WALL])])
    assert scores.shape == (1, 2) and scores[0, 1] > scores[0, 0] + 1.0
    field = DistanceField.around(goal, ObstacleSchedule([WALL], ROBOT.arena), INFLATION, ROBOT.arena)
    expected = -field(np.stack([behind, around])).mean(axis=1)
    np.testing.assert_allclose(scores[0].numpy(), expected, rtol=0, atol=FIELD_ROUNDING)


def test_episodes_ranked_together_score_as_each_alone():
    goals, horizon = [np.array([3.0, 0.0]), np.array([-3.0, 3.0])], 5
    worlds = [[WALL], [Obstacle.circle((-1.0, 1.0), 0.5), Obstacle.box((2.0, -2.0), (0.4, 0.4), velocity=(0.5, 0.0))]]
    observations = [_observation(g, w) for g, w in zip(goals, worlds)]
    paths = np.random.RandomState(0).uniform(-4, 4, (2 * 3, horizon, 2))
    together = CostToGoRanking(ROBOT, NORMALISER, INFLATION, 2)(_plans(paths), _step([0, 1], 3), observations)
    for e in range(2):
        alone = CostToGoRanking(ROBOT, NORMALISER, INFLATION, 1)
        scores = alone(_plans(paths[3 * e : 3 * e + 3]), _step([0], 3), [observations[e]])
        torch.testing.assert_close(together[e], scores[0], atol=0, rtol=0)


def test_the_field_is_built_once_an_episode_and_again_for_a_new_goal_or_a_new_static_obstacle():
    ranking = CostToGoRanking(ROBOT, NORMALISER, INFLATION, 1)
    moving = Obstacle.box((2.0, -2.0), (0.4, 0.4), velocity=(0.5, 0.0))
    first = ranking.field(0, _observation([3.0, 0.0], [WALL, moving]))
    moved = replace(moving, center=(2.5, -2.0))
    assert ranking.field(0, _observation([3.0, 0.0], [WALL, moved])) is first  # moving obstacles are the stages'
    assert ranking.field(0, _observation([3.0, 1.0], [WALL, moved])) is not first
    second = ranking.field(0, _observation([3.0, 1.0], [WALL, Obstacle.circle((-2.0, 2.0), 0.3)]))
    assert ranking.field(0, _observation([3.0, 1.0], [WALL])) is not second
    ranking.forget([0])
    assert ranking.fields == [None]


def test_the_fields_of_many_episodes_are_looked_up_as_each_one_s_own():
    schedule = ObstacleSchedule([WALL], ROBOT.arena)
    fields = [DistanceField.around(np.array(g), schedule, INFLATION, ROBOT.arena) for g in ((3, 0), (-3, 4), (0, -4))]
    points = np.random.RandomState(1).uniform(-6, 6, (3, 7, 2))  # past the arena's edge too
    stacked = bilinear(np.stack([f.values for f in fields]), points, ROBOT.arena, fields[0].cell)
    np.testing.assert_array_equal(stacked, np.stack([f(p) for f, p in zip(fields, points)]))


@pytest.mark.parametrize("method", ["projection", "feasible"])
def test_the_planner_executes_the_safe_plan_of_least_cost_to_go(smoke_models, method):
    env = envs.load("point_mass", "static", task_kwargs={"random": 3})
    observation = env.reset().observation
    config = PlannerConfig(method=method, batch=8, ranking="cost-to-go")
    planner = Planner(smoke_models["states"], config, [0])
    planner.act([observation])
    last = planner.last
    schedule = schedule_from_observation(observation, ROBOT.arena)
    field = DistanceField.around(observation["goal"], schedule, ROBOT.radius + config.margin, ROBOT.arena)
    expected = -field(last.plans[0][..., list(ROBOT.position_indices)]).mean(axis=1)
    np.testing.assert_allclose(last.values[0], expected, rtol=0, atol=FIELD_ROUNDING)
    safe = ~last.unsafe[0]
    if safe.any():
        assert last.values[0, last.chosen[0]] == last.values[0][safe].max()
    planner.reset()
    assert planner.ranking.fields == [None]


def _climbed(paths: np.ndarray, goal, obstacles: list[Obstacle]) -> tuple[torch.Tensor, torch.Tensor]:
    """`CostToGoValue` of plans along `paths` (N, H, 2) of one episode, and its gradient in their positions (m)."""
    field = CostToGoRanking(ROBOT, NORMALISER, INFLATION, 1).field(0, _observation(goal, obstacles))
    step = replace(_step([0], len(paths)), fields=torch.as_tensor(field.values[None], dtype=torch.float32))
    plans = _plans(paths).requires_grad_(True)
    score = CostToGoValue(ROBOT, NORMALISER)(plans, step)
    (gradient,) = torch.autograd.grad(score.sum(), plans)
    bounds = torch.tensor([ROBOT.state[i].bound for i in ROBOT.position_indices])
    return score.detach(), gradient[..., list(ROBOT.position_indices)] / bounds  # per metre


def test_the_cost_to_go_value_is_the_value_models_target_where_the_goal_is_in_sight():
    """Minus the RMS distance to the goal over the plan, in arena units (what `trainer.Value` fits)."""
    goal, paths = np.array([3.0, -1.0]), np.stack([np.linspace([-2.0, 2.0], [1.0, 0.5], 5), np.full((5, 2), 0.7)])
    score, _ = _climbed(paths, goal, [])
    target = -np.sqrt(((paths - goal) ** 2).sum(-1).mean(-1)) / ROBOT.arena
    # bilinear between grid points errs on a distance d by at most cell^2 / (4 d): 1 mm at d >= 2.5 m here
    cell, nearest = 2 * ROBOT.arena / 100, np.linalg.norm(paths - goal, axis=-1).min()
    np.testing.assert_allclose(score.numpy(), target, atol=2 * cell**2 / (4 * nearest) / ROBOT.arena)


def test_guidance_by_the_cost_to_go_climbs_towards_the_gap_in_a_wall():
    """A plan held behind a wall, level with the goal on its far side: the learned value's target climbs
    straight through the wall, the cost-to-go's along it to the gap at its top end."""
    wall = [Obstacle.box((0.0, -1.5), (0.3, 3.5)), Obstacle.box((0.0, 4.2), (0.3, 0.8))]  # a gap at y 2-3.4
    goal, paths = np.array([3.0, 0.0]), np.full((1, 6, 2), [-1.5, 0.0])
    _, open_gradient = _climbed(paths, goal, [])
    _, gradient = _climbed(paths, goal, wall)
    # straight at the goal, but for the bilinear lookup's one-sided slope across a cell: cell / (2 distance)
    cell, distance = 2 * ROBOT.arena / 100, 4.5
    assert abs(open_gradient[0, :, 1].sum()) < cell / distance * abs(open_gradient[0, :, 0].sum())
    assert gradient[0, :, 1].sum() > abs(gradient[0, :, 0].sum())  # more up, towards the gap, than ahead
