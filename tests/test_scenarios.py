"""Scenarios of one's own (`envs.register_scenario`, `module:ATTRIBUTE`), the two harder scenarios shipped
beyond the paper's (`crowded`, `gaps`), and the paper's three drawing exactly what they drew before."""

import json
import re
from dataclasses import replace

import gymnasium
import numpy as np
import pytest

import envs
from safediff.planning import PlannerConfig

ROBOTS = ("point_mass", "quadrotor2d")
# More circles than the default pool's 8 slots: the scenario's own counts size the pool.
TEN_CIRCLES = envs.Scenario("ten_circles", static_circles=10)
NOT_A_SCENARIO = "ten circles"

# Drawn by main before the scenarios could be registered (issue 22): the committed results' episodes.
DYNAMIC_SEED_7 = {
    "obstacles": [
        {
            "shape": "box",
            "center": [-0.6078686542591649, 2.142591383885666],
            "half_size": [0.06526165787479143, 0.2059837584480229],
        },
        {
            "shape": "box",
            "center": [0.010654269550188111, -4.144514300765323],
            "half_size": [0.24559790239932056, 0.15769917408208672],
        },
        {
            "shape": "box",
            "center": [1.7551320346523642, 2.9462829258468375],
            "half_size": [0.10368779602037424, 0.149976500165112],
        },
        {
            "shape": "box",
            "center": [-2.065076944666017, 4.044173084050522],
            "half_size": [0.1261882266297077, 0.06318726938118102],
        },
        {
            "shape": "box",
            "center": [4.232134375330463, -4.617575869850523],
            "half_size": [0.0926770707159831, 0.1404247923635366],
        },
        {"shape": "circle", "center": [-2.513458734356825, 0.45190475370900174], "radius": 0.34021956698564904},
        {"shape": "circle", "center": [1.5334059742470494, -0.2925685423273565], "radius": 0.4636513499546925},
        {"shape": "circle", "center": [0.6998264732509982, -2.158018407382562], "radius": 0.18193963611911804},
        {"shape": "circle", "center": [-0.7326124797225373, -0.6941110038286364], "radius": 0.28113717301856017},
        {"shape": "circle", "center": [4.232437617497897, 1.6997262793511023], "radius": 0.35375194745353555},
        {
            "shape": "box",
            "center": [4.593331575245156, 4.350995680023752],
            "half_size": [0.06062573813459152, 0.11177053697275943],
            "velocity": [1.7420044041884433, -0.13838001855798865],
        },
        {
            "shape": "box",
            "center": [-3.472702307643045, -1.5407827454890746],
            "half_size": [0.21829534297967945, 0.07622212846958279],
            "velocity": [-0.877869151637785, -0.9979054784098014],
        },
        {
            "shape": "circle",
            "center": [-4.440755382053237, 3.631843546461699],
            "radius": 0.16620056018631496,
            "velocity": [-1.1171846377443289, -0.12117750287877893],
        },
        {
            "shape": "circle",
            "center": [4.353510677711684, -2.068376235250218],
            "radius": 0.4187043827727609,
            "velocity": [-1.6544946831730833, 1.8835046509081765],
        },
    ],
    "start": [3.4534515876397336, -3.3172469463275567],
    "goal": [0.49714120800727457, -3.352833412209871],
}
STATIC_SEED_3 = {
    "centers": [
        [-2.0239753922638375, 0.10412627343890613],
        [-3.572972443734285, -2.7933370324076363],
        [-4.64454712964968, -0.41973974265017233],
        [1.6991576014099694, 0.8894202367754662],
        [-0.5889369822841521, -3.3203050422679343],
        [-1.0490686003037153, 4.086419027526909],
        [3.6332428669167474, 3.11839752451462],
        [-0.15589812618430354, -1.308995862222611],
        [4.354708056339011, -2.4877452338932837],
        [1.9157613069868233, -2.1832969790083734],
    ],
    "start": [2.2631949842803722, -0.19760043914589964],
    "goal": [3.4210318587664688, 2.447523234243593],
}


def _episode(robot: str, scenario: str, seed: int):
    env = envs.load(robot, scenario, task_kwargs={"random": seed})
    observation = env.reset().observation
    return env, env.physics.schedule, env.physics.robot_position(), observation["goal"]


def test_the_papers_scenarios_draw_what_they_drew_before():
    _, schedule, start, goal = _episode("point_mass", "dynamic", 7)
    assert {"obstacles": schedule.to_list(), "start": start.tolist(), "goal": goal.tolist()} == DYNAMIC_SEED_7
    _, schedule, start, goal = _episode("quadrotor2d", "static", 3)
    assert {"centers": schedule.centers.tolist(), "start": start.tolist(), "goal": goal.tolist()} == STATIC_SEED_3


def test_a_scenario_named_module_attribute_is_registered_with_every_robots_task_and_id():
    rules = envs.scenario("test_scenarios:TEN_CIRCLES")
    assert rules is envs.SCENARIOS["ten_circles"] is envs.scenario("ten_circles")
    assert envs.register_scenario(replace(TEN_CIRCLES)) is rules  # an equal one again: the registered one
    assert {(robot, "ten_circles") for robot in envs.ROBOTS} <= set(envs.all_tasks())
    env = envs.load("quadrotor2d", "test_scenarios:TEN_CIRCLES", task_kwargs={"random": 0})
    env.reset()
    assert len(env.physics.schedule) == 10 and not env.physics.schedule.is_box.any()
    assert env.physics.pool.circles == 10
    gym_env = gymnasium.make("safediff/PointMass-Ten_circles-v0")
    flat, info = gym_env.reset(seed=0)
    assert info["obstacles"]["obstacle_mask"].shape == (18,) and info["obstacles"]["obstacle_mask"].sum() == 10
    assert flat.shape == gym_env.observation_space.shape
    gym_env.close()


def test_a_robot_registered_after_a_scenario_gets_its_task_and_id():
    envs.scenario("test_scenarios:TEN_CIRCLES")
    later = envs.register(replace(envs.robot_spec("point_mass"), name="point_mass_later", title="PointMassLater"))
    assert len(envs.load(later.name, "ten_circles", task_kwargs={"random": 1}).reset().observation["state"]) == 4
    assert envs.gym_id(later, "ten_circles") == "safediff/PointMassLater-Ten_circles-v0" in gymnasium.registry


@pytest.mark.parametrize("name", ["Crowded", "two-words", "2fast", "", "my:scenario", "with space"])
def test_a_scenario_name_that_cannot_be_an_id_is_refused(name):
    with pytest.raises(ValueError, match="not a lower-case identifier"):
        envs.register_scenario(envs.Scenario(name))
    assert name not in envs.SCENARIOS


def test_a_taken_name_and_what_is_no_scenario_are_refused():
    with pytest.raises(ValueError, match="a different scenario named 'static' is already registered"):
        envs.register_scenario(envs.Scenario("static", static_boxes=1))
    with pytest.raises(ValueError, match="a different scenario named 'gaps' is already registered"):
        envs.register_scenario(envs.Scenario("gaps", static_boxes=3, static_circles=3))  # the same numbers, no wall
    with pytest.raises(TypeError, match="takes an envs.Scenario, got dict"):
        envs.register_scenario({"name": "mine"})
    assert envs.SCENARIOS["static"].static_boxes == 5


@pytest.mark.parametrize(
    ("reference", "problem"),
    [
        ("no_such_module_here:RULES", "cannot import module 'no_such_module_here'"),
        ("test_scenarios:MISSING", "module 'test_scenarios' has no attribute 'MISSING'"),
        ("test_scenarios:NOT_A_SCENARIO", "test_scenarios.NOT_A_SCENARIO is str, not an envs.Scenario"),
        ("nonesuch", "unknown scenario 'nonesuch'"),
    ],
)
def test_a_scenario_reference_that_names_no_scenario_is_refused_with_the_registered_ones(reference, problem):
    for find in (lambda: envs.scenario(reference), lambda: envs.load("point_mass", reference)):
        with pytest.raises(ValueError, match=re.escape(problem)) as error:
            find()
        assert "'crowded', 'dynamic', 'empty', 'gaps'" in str(error.value)


@pytest.mark.parametrize("robot", ROBOTS)
def test_crowded_draws_twice_the_moving_obstacles_of_dynamic_twice_as_fast(robot):
    rules, dynamic = envs.SCENARIOS["crowded"], envs.SCENARIOS["dynamic"]
    assert rules.moving_count == 2 * dynamic.moving_count and rules.max_speed == 2 * dynamic.max_speed
    fastest = 0.0
    for seed in range(10):
        env, schedule, start, goal = _episode(robot, "crowded", seed)
        assert len(schedule) == 16 and schedule.is_box.sum() == 8 and schedule.moving.sum() == 8
        assert env.physics.pool == envs.ObstaclePool()  # the default slots: observations shaped as dynamic's
        distances = np.linalg.norm(schedule.centers[:, None] - schedule.centers[None], axis=-1)
        assert np.all(distances[~np.eye(16, dtype=bool)] >= rules.min_spacing)
        assert np.all(np.abs(schedule.initial_velocities) <= rules.max_speed)
        fastest = max(fastest, np.abs(schedule.initial_velocities).max())
        assert np.all(schedule.signed_distance(start, 0.0) >= rules.start_clearance)
        assert np.all(schedule.signed_distance(goal, 0.0)[~schedule.moving] >= rules.goal_clearance)
    assert fastest > dynamic.max_speed


def test_obstacles_that_box_the_next_one_in_are_scattered_again_and_other_layouts_are_as_they_were():
    """Crowded's 16 obstacles, each 2 m from the others, leave the next one no room about once in 1 500
    draws (RandomState 1110 here): the scatter starts over from where the random state stands, so a
    draw that never needed to is unchanged, as the committed results' layouts are."""
    rules = envs.SCENARIOS["crowded"]
    with pytest.raises(envs.obstacles.NoRoom):
        rules._place(np.random.RandomState(1110), 5.0, lambda center: True)
    boxed_in = rules.sample_obstacles(np.random.RandomState(1110), 5.0)
    centers = np.array([o.center for o in boxed_in.obstacles])
    distances = np.linalg.norm(centers[:, None] - centers[None], axis=-1)
    assert len(centers) == 16 and np.all(distances[~np.eye(16, dtype=bool)] >= rules.min_spacing)
    once = rules._place(np.random.RandomState(7), 5.0, lambda center: True)
    assert rules.sample_obstacles(np.random.RandomState(7), 5.0).obstacles == tuple(once)


@pytest.mark.parametrize("robot", ROBOTS)
def test_gaps_puts_the_goal_behind_a_wall_with_narrow_gaps_the_robot_fits_through(robot):
    spec, rules = envs.robot_spec(robot), envs.SCENARIOS["gaps"]
    assert 2 * (spec.radius + PlannerConfig().margin) < rules.gap_width  # passable with the planner's margin
    assert rules.gap_width == rules.min_spacing - 2 * rules.size_range[1]  # the narrowest gap the paper draws
    arena, half = spec.arena, rules.wall_half_thickness
    gap_counts = set()
    for seed in range(20):
        _, schedule, start, goal = _episode(robot, "gaps", seed)
        wall = (schedule.centers[:, 0] == 0) & (schedule.sizes[:, 0] == half) & schedule.is_box
        assert not schedule.moving.any()
        pieces = sorted(
            zip(
                schedule.centers[wall, 1] - schedule.sizes[wall, 1], schedule.centers[wall, 1] + schedule.sizes[wall, 1]
            )
        )
        assert pieces[0][0] == pytest.approx(-arena) and pieces[-1][1] == pytest.approx(arena)
        gaps = [(low, high) for (_, low), (high, _) in zip(pieces, pieces[1:])]
        assert [high - low for low, high in gaps] == pytest.approx([rules.gap_width] * len(gaps))
        gap_counts.add(len(gaps))
        assert start[0] * goal[0] < 0  # on opposite sides: every path goes through a gap
        assert min(abs(start[0]), abs(goal[0])) > half + rules.start_clearance
        assert np.all(schedule.signed_distance(start, 0.0) >= rules.start_clearance)
        others = schedule.obstacles[int(wall.sum()) :]
        walls = envs.ObstacleSchedule(schedule.obstacles[: int(wall.sum())], arena)
        for obstacle in others:  # no obstacle narrows a gap: its surface keeps the scenario's least gap from the wall
            assert walls.signed_distance(np.array(obstacle.center), 0.0).min() - max(obstacle.size) >= (
                rules.min_spacing - 2 * rules.size_range[1] - 1e-12
            )
        for low, high in gaps:  # through a gap's middle the robot keeps half the gap from every obstacle
            line = np.stack([np.linspace(-half, half, 11), np.full(11, (low + high) / 2)], axis=-1)
            assert schedule.signed_distance(line, 0.0).min() == pytest.approx(rules.gap_width / 2)
    assert gap_counts == {1, 2}


def test_a_robot_wider_than_the_gaps_is_refused_with_the_arena_that_fits_it():
    robot = replace(envs.robot_spec("quadrotor2d"), radius=0.2)
    envs.SCENARIOS["gaps"].check_robot(robot)
    with pytest.raises(ValueError, match=r"fits through the wall's gaps.*0\.3 m wide.*at least 6\.67 m"):
        envs.GapScenario("narrow", gap_width=0.3).check_robot(robot)


@pytest.mark.parametrize("scenario", ["crowded", "gaps"])
def test_the_new_scenarios_rules_are_recorded_as_json_reads_them_back(scenario):
    rules = envs.SCENARIOS[scenario].for_robot(envs.robot_spec("point_mass"))
    assert rules == envs.SCENARIOS[scenario]  # the paper's robots get the numbers unchanged
    described = rules.describe()
    assert json.loads(json.dumps(described)) == described
    if scenario == "gaps":
        assert {"gap_width": 1.0, "gap_count": [1, 2], "wall_half_thickness": 0.25}.items() <= described.items()


def test_a_gaps_layout_may_hold_no_moving_obstacle_and_a_crowded_one_may():
    moving = envs.Layout(envs.ObstacleSchedule([envs.Obstacle.circle((1.0, 1.0), 0.3, velocity=(1.0, 0.0))]))
    with pytest.raises(ValueError, match="scenario 'gaps' has no moving obstacles.*--scenario crowded"):
        moving.check_scenario(envs.SCENARIOS["gaps"])
    moving.check_scenario(envs.SCENARIOS["crowded"])
