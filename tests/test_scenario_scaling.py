"""Scenarios scale with the robot: the paper's robots keep the paper's rules exactly, a small slow
robot gets them shrunk and slowed (and its drawn layouts keep to them), and a robot the rules'
obstacles leave no gap for is refused at `envs.load`, naming the fix."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import envs
from envs import SCENARIOS, Layout, ObstacleSchedule
from safediff.evaluation.episodes import EpisodeResult, evaluate
from safediff.planning import PlannerConfig
from safediff.reproduce.cache import Cell, Reproduction
from test_registry import _spec, _write_robot

SEEDS = 150  # episodes drawn per check: every seed's layout is checked against the scaled rules


def _robot(folder, name: str, arena: float, **changes) -> envs.RobotSpec:
    """The test files' two-body robot (radius 0.206 m) in an arena of half-width `arena`, registered."""
    (folder / name).mkdir()
    spec = _spec(name=name, title=name.title().replace("_", ""), scene=_write_robot(folder / name), arena=arena)
    return envs.register(replace(spec, **changes))


@pytest.fixture(scope="module")
def small_slow(tmp_path_factory) -> envs.RobotSpec:
    """Half the paper's arena, a sixth of its speed: lengths x0.5, speeds x0.16."""
    return _robot(tmp_path_factory.mktemp("robots"), "small_slow", arena=2.5, speed=0.8)


@pytest.mark.parametrize("robot", ["point_mass", "quadrotor2d", "unicycle"])
def test_the_paper_robots_and_the_example_get_the_papers_rules_exactly(robot):
    spec = envs.robot_spec(robot)
    assert spec.top_speed == 5.0  # the bound of their planar velocity entries
    for name, rules in SCENARIOS.items():
        assert rules.for_robot(spec) == rules  # every number bit for bit: the committed results stay valid
        assert envs.load(robot, name, task_kwargs={"random": 0}).task.scenario == rules


def test_a_small_slow_robot_gets_sizes_spacing_and_clearances_halved_and_speeds_scaled(small_slow):
    rules = envs.load(small_slow.name, "dynamic", task_kwargs={"random": 0}).task.scenario
    assert rules.size_range == (0.05, 0.25) and rules.min_spacing == 1.0
    # the goal's clearance halved would be 0.1 m, less than the robot's radius: the robot fits at the goal
    assert small_slow.radius > 0.1
    assert (rules.start_clearance, rules.goal_clearance) == (0.5, small_slow.radius)
    # its body reaches over the edge no further than the paper's robots' may, 0.125 m of their arena halved
    assert rules.edge_clearance == pytest.approx(small_slow.radius - 0.0625)
    assert rules.max_speed == pytest.approx(2.5 * 0.8 / 5.0)
    assert rules.describe() == {
        **{k: getattr(SCENARIOS["dynamic"], k) for k in ("name", "static_boxes", "static_circles")},
        **{k: getattr(SCENARIOS["dynamic"], k) for k in ("moving_boxes", "moving_circles")},
        "size_range": [0.05, 0.25],
        "min_spacing": 1.0,
        "max_speed": rules.max_speed,
        "start_clearance": 0.5,
        "goal_clearance": small_slow.radius,
        "edge_clearance": rules.edge_clearance,
    }


def test_the_layouts_drawn_for_a_small_slow_robot_keep_to_the_scaled_rules(small_slow):
    env = envs.load(small_slow.name, "dynamic")
    rules = env.task.scenario
    largest_size, fastest, nearest_edge = 0.0, 0.0, np.inf
    for seed in range(SEEDS):
        env.task.seed(seed)
        state = env.reset().observation["state"]
        schedule = env.physics.schedule
        assert len(schedule) == 14
        sides = np.where(schedule.is_box[:, None], 2 * schedule.sizes, schedule.sizes)
        assert np.all((sides >= 0.05) & (sides <= 0.25))
        assert np.all(np.abs(schedule.centers) + schedule.sizes <= 2.5)
        gaps = np.linalg.norm(schedule.centers[:, None] - schedule.centers[None], axis=-1)
        assert np.all(gaps[~np.eye(14, dtype=bool)] >= 1.0)
        assert np.all(np.abs(schedule.initial_velocities) <= rules.max_speed)
        start, goal = state[list(small_slow.position_indices)], env.physics.goal
        assert schedule.signed_distance(start, 0.0).min() >= 0.5
        assert schedule.signed_distance(goal, 0.0)[~schedule.moving].min() >= small_slow.radius
        assert np.all(np.abs(start) <= 2.5 - rules.edge_clearance) and np.all(
            np.abs(goal) <= 2.5 - rules.edge_clearance
        )
        nearest_edge = min(nearest_edge, 2.5 - np.abs(np.concatenate([start, goal])).max())
        largest_size, fastest = max(largest_size, sides.max()), max(fastest, np.abs(schedule.initial_velocities).max())
    assert largest_size > 0.24 and fastest > 0.9 * rules.max_speed  # the whole scaled range is drawn
    assert nearest_edge < rules.edge_clearance + 0.05  # starts and goals drawn up to their edge clearance


def test_an_evaluation_records_the_rules_its_episodes_were_drawn_by(small_slow):
    models = SimpleNamespace(
        robot=small_slow, trajectory="states", diffusion_path="none", fingerprint="none", device=torch.device("cpu")
    )
    results = [EpisodeResult(0, "success", 3, 0.4, 0.4, 0, [0.0], [0.0], [1])]
    summary = evaluate(models, "static", PlannerConfig(), 1, runner=lambda *args, **kwargs: results)
    assert summary["scenario"] == "static"
    assert summary["scenario_rules"] == SCENARIOS["static"].for_robot(small_slow).describe()
    assert summary["scenario_rules"]["min_spacing"] == 1.0


def test_the_top_speed_is_the_planar_velocity_bound_unless_the_spec_gives_one(small_slow):
    slow_states = tuple(replace(c, bound=0.7) if c.quantity == "velocity" else c for c in small_slow.state)
    assert replace(small_slow, speed=None, state=slow_states).top_speed == 0.7
    assert small_slow.top_speed == 0.8
    with pytest.raises(ValueError, match="speed must be positive and finite"):
        replace(small_slow, speed=0.0)


def test_an_arena_too_small_for_the_robot_between_obstacles_is_refused_with_the_fix(tmp_path):
    cramped = _robot(tmp_path, "cramped", arena=1.0)  # obstacles 0.4 m apart, up to 0.1 m: a 0.2 m gap
    for scenario in ("static", "dynamic"):
        with pytest.raises(ValueError) as refused:
            envs.load(cramped.name, scenario)
        message = str(refused.value)
        assert "leave a gap the robot fits through" in message and f"scenario {scenario!r}" in message
        assert "a gap of 0.2 m, narrower than the robot (0.412 m across)" in message
        assert "fix: an arena of half-width at least 2.06 m (RobotSpec.arena)" in message
    envs.load(cramped.name, "empty").reset()  # no obstacles: nothing to pass between
    layout = Layout(ObstacleSchedule([envs.Obstacle.circle((0.5, 0.5), 0.1)], arena=1.0), start=(-0.5, -0.5))
    envs.load(cramped.name, "static", task_kwargs={"layout": layout}).reset()  # a layout decides its own obstacles
    wide_enough = _robot(tmp_path, "wide_enough", arena=5 * 2 * cramped.radius + 1e-3)
    envs.load(wide_enough.name, "dynamic", task_kwargs={"random": 0}).reset()


def test_a_cell_of_a_robot_with_scaled_rules_is_keyed_by_them(small_slow):
    """Layouts drawn by other rules are other episodes: the cells of a robot whose scaled rules are not the
    paper's name them (a rule changed renames its cells, which then run again); the paper's robots' cells
    keep the names they had."""
    rules = Reproduction._rules("dynamic", small_slow)
    assert json.loads(rules) == SCENARIOS["dynamic"].for_robot(small_slow).describe()
    assert Reproduction._rules("dynamic", envs.ROBOTS["point_mass"]) == ""
    cell = Cell(small_slow.name, "dynamic", "feasible", "states", PlannerConfig(method="feasible"), 100, 200, "abc")
    keyed = replace(cell, rules=rules)
    assert "scenario_rules" not in cell.key() and keyed.key() == {**cell.key(), "scenario_rules": json.loads(rules)}
    older = replace(keyed, rules=json.dumps({**json.loads(rules), "edge_clearance": 0.0}, sort_keys=True))
    assert len({cell.name, keyed.name, older.name}) == 3
