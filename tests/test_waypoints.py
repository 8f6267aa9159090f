"""`feasible`'s aim at the waypoint in sight: the goal where it is in sight, the corner the shortest way
turns round where it is not, a chain of them that leads to the goal, and closed loop through a gap."""

import numpy as np
import pytest

import envs
from envs import Obstacle, ObstacleSchedule
from safediff.evaluation.episodes import run_episodes
from safediff.evaluation.records import settings_key
from safediff.models.checkpoint import Models
from safediff.paths import robot_checkpoints
from safediff.planning import Planner, PlannerConfig
from safediff.planning.cost_to_go import WAYPOINT_PROGRESS, DistanceField, _crosses
from safediff.planning.fields import Waypoints
from safediff.planning.methods import with_method_defaults
from safediff.planning.regions import schedule_from_observation

ROBOT = envs.ROBOTS["point_mass"]
INFLATION = ROBOT.radius + PlannerConfig().margin
GAP = (0.0, 1.0)  # the wall at x = 0 is open between these heights
WALL = [Obstacle.box((0.0, -2.5), (0.25, 2.5)), Obstacle.box((0.0, 3.0), (0.25, 2.0))]


def _field(goal, obstacles: list[Obstacle], **options) -> DistanceField:
    return DistanceField.around(np.asarray(goal, float), ObstacleSchedule(obstacles), INFLATION, ROBOT.arena, **options)


def _in_sight(field: DistanceField, start: np.ndarray, end: np.ndarray) -> bool:
    """The straight line misses the obstacles as `DistanceField.waypoint` sees them (shrunk by a cell)."""
    centers, half, is_box = field.shapes
    return not _crosses(start, end, centers, np.maximum(half - field.cell, 0.0), is_box)


def test_the_waypoint_is_the_goal_where_it_is_in_sight():
    field = _field([3.0, -2.0], WALL)
    for position in ([0.3, -4.9], [4.0, 4.0], [2.0, 0.5]):  # beside the wall, on the goal's side
        assert field.waypoint(np.array(position)) is field.goal
    open_field = _field([3.0, -2.0], [])
    assert open_field.waypoint(np.array([-4.0, 4.0])) is open_field.goal


def test_behind_a_wall_the_waypoints_lead_through_its_gap():
    """From behind the wall the way turns first round the gap's near corner, then round its far one; a
    waypoint sees up to a cell round a corner, so it lies within two cells of the enlarged gap's mouth."""
    field = _field([3.0, -2.0], WALL)
    wall, slack = 0.25 + INFLATION, 2 * field.cell  # the enlarged wall's half thickness
    bottom, top = GAP[0] + INFLATION, GAP[1] - INFLATION  # the enlarged gap
    first = field.waypoint(np.array([-3.0, -2.0]))
    assert abs(first[0]) <= wall + slack and bottom - slack <= first[1] <= top + slack
    second = field.waypoint(first)
    assert second[0] >= wall and field.waypoint(second) is field.goal


@pytest.mark.parametrize("seed", range(10))
def test_waypoints_lead_from_each_start_of_the_gaps_scenario_to_its_goal(seed):
    """Each waypoint is in sight of the one before, nearer the goal by the field, and the chain reaches
    the goal no longer than the field's way: each hop adds at most `WAYPOINT_PROGRESS` of the way left
    and two cells (the grid point beside the corner)."""
    observation = envs.load("point_mass", "gaps", task_kwargs={"random": seed}).reset().observation
    waypoints = Waypoints(ROBOT, INFLATION, 1)
    field = waypoints.field(0, observation)
    position = np.asarray(observation["state"])[list(ROBOT.position_indices)]
    chain = [position]
    while chain[-1] is not field.goal and len(chain) < 10:
        chain.append(field.waypoint(chain[-1]))
    assert chain[-1] is field.goal, f"no way to the goal after {len(chain) - 1} waypoints"
    hops = len(chain) - 1
    lengths = [float(field(p)) for p in chain[:-1]] + [0.0]  # the start, the grid points, the goal
    assert all(later < earlier for earlier, later in zip(lengths, lengths[1:]))
    assert all(_in_sight(field, a, b) for a, b in zip(chain, chain[1:]))
    travelled = sum(np.linalg.norm(b - a) for a, b in zip(chain, chain[1:]))
    assert travelled <= lengths[0] * (1 + WAYPOINT_PROGRESS * hops) + 2 * field.cell * hops
    np.testing.assert_array_equal(waypoints([0], [observation])[0], field.waypoint(position))


def test_a_wall_across_the_arena_is_gone_round_however_long_the_way():
    """A wall from the bottom edge to 2 m below the top: the oracle's field, whose way costs 10 m a metre
    inside an obstacle, runs through the wall (1 m, enlarged); the waypoints' field goes round its end."""
    wall = [Obstacle.box((0.0, -1.0), (0.25, 4.0))]
    goal, start = np.array([1.0, -4.0]), np.array([-1.0, -4.0])
    round_its_end = 2 * (3.0 + INFLATION - start[1])  # at least: up to the enlarged end and down again
    observation = {
        "goal": goal,
        "obstacle_position": np.array([o.center for o in wall]),
        "obstacle_velocity": np.zeros((1, 2)),
        "obstacle_size": np.array([o.size for o in wall]),
        "obstacle_is_box": np.ones(1),
        "obstacle_mask": np.ones(1),
        "state": np.zeros(ROBOT.state_dim),
    }
    observation["state"][list(ROBOT.position_indices)] = start
    schedule = schedule_from_observation(observation, ROBOT.arena)
    through = DistanceField.around(goal, schedule, INFLATION, ROBOT.arena)
    assert through(start) < round_its_end
    waypoints = Waypoints(ROBOT, INFLATION, 1)
    assert waypoints.field(0, observation)(start) >= round_its_end
    assert waypoints([0], [observation])[0][1] >= 3.0  # the wall's end, 7 m up


def test_feasible_aims_at_the_waypoint_by_default_and_the_other_methods_keep_the_goal_and_their_cells(smoke_models):
    models = smoke_models["states"]
    feasible = with_method_defaults(PlannerConfig(method="feasible"), models)
    assert feasible.aim == "waypoint" and settings_key(feasible)["aim"] == "waypoint"
    projection = with_method_defaults(PlannerConfig(), models)
    assert projection.aim == "goal" and settings_key(projection) == settings_key(PlannerConfig())
    assert with_method_defaults(PlannerConfig(method="feasible", aim="goal"), models).aim == "goal"


def test_in_the_open_the_waypoint_planner_is_the_goal_planner_bit_for_bit(smoke_models):
    env = envs.load("point_mass", "empty", task_kwargs={"random": 5})
    observation = env.reset().observation
    actions = [
        Planner(smoke_models["states"], PlannerConfig(method="feasible", batch=4).with_settings(aim=aim), [5]).act(
            [observation]
        )
        for aim in ("goal", "waypoint")
    ]
    np.testing.assert_array_equal(actions[0], actions[1])


@pytest.mark.parametrize("robot", ["point_mass", "quadrotor2d"])
def test_feasible_finds_the_gap_it_does_not_find_aimed_at_the_goal(robot):
    """Closed loop with the shipped models: a wall with one gap 1 m wide between start and goal."""
    arena = envs.ROBOTS[robot].arena
    layout = envs.Layout(ObstacleSchedule(WALL, arena), start=(-2.0, -1.5), goal=(2.0, -1.5))
    models = Models.load(robot_checkpoints(robot), robot, dynamics=True)
    outcomes = {
        aim: run_episodes(
            models,
            "static",
            PlannerConfig(method="feasible").with_settings(aim=aim),
            1,
            progress=False,
            layouts=[layout],
        )[0].outcome
        for aim in ("goal", "waypoint")
    }
    assert outcomes == {"goal": "timeout", "waypoint": "success"}
