"""The obstacle schedule: wall bounces, the mocap bodies at every substep, random layouts, explicit layouts,
and the layouts refused (a start or goal inside an obstacle, a file of the wrong shape, no room for a start,
obstacles of a kind the scenario never draws)."""

import json

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import SCENARIOS, Layout, Obstacle, ObstacleSchedule, Scenario
from safediff.cli import main

ARENA = 5.0


@st.composite
def obstacles(draw) -> Obstacle:
    shape = draw(st.sampled_from(["circle", "box"]))
    size = draw(st.tuples(st.floats(0.05, 0.5), st.floats(0.05, 0.5)))
    size = size if shape == "box" else (size[0], size[0])
    fraction = draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
    velocity = draw(st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
    return Obstacle(shape, tuple(f * (ARENA - s) for f, s in zip(fraction, size)), size, velocity)


@settings(max_examples=100, deadline=None)
@given(st.lists(obstacles(), min_size=1, max_size=6), st.floats(0, 100))
def test_bouncing_obstacles_stay_inside_the_arena_and_move_continuously(items, time):
    schedule = ObstacleSchedule(items)
    times = time + np.linspace(0, 1, 101)
    positions = schedule.positions(times)
    assert np.all(np.abs(positions) + schedule.sizes <= ARENA + 1e-9)
    np.testing.assert_allclose(schedule.positions(0.0), schedule.centers, atol=1e-12)
    steps = np.abs(np.diff(positions, axis=0))
    assert np.all(steps <= np.abs(schedule.initial_velocities) * 0.01 + 1e-9)


def test_a_bounce_flips_the_velocity_component_toward_the_wall():
    schedule = ObstacleSchedule([Obstacle.circle((4.0, 0.0), 0.5, velocity=(1.0, 0.5))])
    # The circle's edge reaches x = 5 after 0.5 s, then it comes back.
    np.testing.assert_allclose(schedule.positions(1.0)[0], [4.0, 0.5])
    np.testing.assert_allclose(schedule.velocities(1.0)[0], [-1.0, 0.5])
    np.testing.assert_allclose(schedule.velocities(0.2)[0], [1.0, 0.5])


def test_over_horizon_matches_positions():
    schedule = SCENARIOS["dynamic"].sample_obstacles(np.random.RandomState(0), ARENA)
    horizon = schedule.over_horizon(1.3, 0.1, 20)
    assert horizon.shape == (20, 14, 2)
    np.testing.assert_allclose(horizon[7], schedule.positions(1.3 + 0.7))


def test_mocap_bodies_follow_the_schedule_at_every_substep(monkeypatch, robot_name):
    env = envs.load(robot_name, "dynamic", task_kwargs={"random": 2})
    env.reset()
    physics = env.physics
    seen = []
    step = mujoco.mj_step

    def recording_step(model, data, *args):
        seen.append((data.time, data.mocap_pos.copy()))
        step(model, data, *args)

    monkeypatch.setattr(mujoco, "mj_step", recording_step)
    action = envs.ROBOTS[robot_name].actions.centre
    for _ in range(3):
        env.step(action)
    substeps = round(envs.ROBOTS[robot_name].control_timestep / physics.timestep())
    assert len(seen) == 3 * substeps
    plane = list(envs.ROBOTS[robot_name].plane)
    mocap = physics._obstacle_mocaps
    for time, positions in seen:
        np.testing.assert_allclose(positions[mocap][:, plane], physics.schedule.positions(time), atol=1e-12)
    np.testing.assert_allclose(
        physics.data.mocap_pos[mocap][:, plane], physics.schedule.positions(physics.data.time), atol=1e-12
    )


@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_random_layouts_follow_the_protocol(scenario):
    rules = SCENARIOS[scenario]
    for seed in range(40):
        env = envs.load("point_mass", scenario, task_kwargs={"random": seed})
        observation = env.reset().observation
        physics = env.physics
        schedule = physics.schedule
        assert len(schedule) == (10 if scenario == "static" else 14)
        assert schedule.is_box.sum() == len(schedule) / 2
        assert schedule.moving.sum() == (0 if scenario == "static" else 4)
        distances = np.linalg.norm(schedule.centers[:, None] - schedule.centers[None], axis=-1)
        assert np.all(distances[~np.eye(len(schedule), dtype=bool)] >= rules.min_spacing)
        side = np.where(schedule.is_box[:, None], 2 * schedule.sizes, schedule.sizes)
        assert np.all((side >= 0.1) & (side <= 0.5))
        assert np.all(np.abs(schedule.initial_velocities) <= rules.max_speed)
        start, goal = physics.robot_position(), observation["goal"]
        assert np.all(schedule.signed_distance(start, 0.0) >= rules.start_clearance)
        assert np.linalg.norm(goal - start) > envs.DEFAULT_GOAL_RADIUS
        assert np.all(schedule.signed_distance(goal, 0.0)[~schedule.moving] >= rules.goal_clearance)
        assert np.all(np.abs(goal) <= ARENA) and np.all(np.abs(start) <= ARENA)


def test_unused_slots_are_parked_and_cannot_collide():
    env = envs.load("point_mass", "static", task_kwargs={"random": 0})
    env.reset()
    model, physics = env.physics.model, env.physics
    observation = env.task.get_observation(physics)
    assert observation["obstacle_mask"].sum() == 10
    used = set(physics._obstacle_mocaps.tolist())
    for geom in list(physics._box_geoms) + list(physics._circle_geoms):
        mocap = physics._mocap_of_geom[geom]
        if mocap not in used:
            assert model.geom_conaffinity[geom] == 0 and model.geom_contype[geom] == 0
            assert model.body_conaffinity[model.geom_bodyid[geom]] == 0
            assert np.linalg.norm(physics.data.mocap_pos[mocap]) >= 50


def test_signed_distance_of_circles_and_boxes():
    schedule = ObstacleSchedule([Obstacle.circle((0.0, 0.0), 1.0), Obstacle.box((3.0, 0.0), (0.5, 1.0))])
    points = np.array([[0.0, 0.0], [2.0, 0.0], [3.0, 0.5], [4.0, 2.0]])
    np.testing.assert_allclose(
        schedule.signed_distance(points, 0.0),
        [[-1.0, 2.5], [1.0, 0.5], [np.hypot(3, 0.5) - 1, -0.5], [np.hypot(4, 2) - 1, np.hypot(0.5, 1.0)]],
    )


def test_layout_json_round_trip_and_use(tmp_path):
    layout = Layout(
        ObstacleSchedule(
            [Obstacle.circle((1.0, 1.0), 0.3), Obstacle.box((-2.0, 0.0), (0.2, 0.4), velocity=(1.0, 0.0))]
        ),
        start=(0.0, -3.0),
        goal=(3.0, 3.0),
    )
    path = tmp_path / "layout.json"
    layout.save(path)
    loaded = Layout.load(path)
    assert loaded.to_dict() == layout.to_dict()
    env = envs.load("point_mass", "dynamic", task_kwargs={"layout": str(path), "random": 0})
    observation = env.reset().observation
    np.testing.assert_allclose(observation["goal"], [3.0, 3.0])
    np.testing.assert_allclose(observation["state"][[0, 2]], [0.0, -3.0])
    np.testing.assert_allclose(observation["obstacle_position"][:2], [[1.0, 1.0], [-2.0, 0.0]])


def test_layout_without_start_and_goal_draws_them_by_the_scenario_rules():
    layout = Layout(ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5)]))
    env = envs.load("point_mass", "static", task_kwargs={"layout": layout, "random": 0})
    starts = {tuple(env.reset().observation["state"][[0, 2]]) for _ in range(3)}
    assert len(starts) == 3
    for start in starts:
        assert np.linalg.norm(start) - 0.5 >= 1.0


def test_larger_layouts_get_a_larger_pool():
    layout = Layout(ObstacleSchedule([Obstacle.circle((-4.5 + i, 4.0), 0.2) for i in range(10)]), goal=(0.0, -4.0))
    env = envs.load("point_mass", "static", task_kwargs={"layout": layout, "random": 0})
    assert env.reset().observation["obstacle_mask"].sum() == 10


@pytest.mark.parametrize(
    "entry, field",
    [
        ({"shape": "circle", "center": [0, 0], "radius": 0.0}, "radius"),
        ({"shape": "circle", "center": [0, 0], "radius": -1.0}, "radius"),
        ({"shape": "box", "center": [0, 0], "half_size": [0.2, -0.1]}, "half_size"),
        ({"shape": "box", "center": [float("nan"), 0], "half_size": [0.2, 0.1]}, "center"),
        ({"shape": "circle", "center": [0, 0], "radius": 0.2, "velocity": [float("inf"), 0]}, "velocity"),
        ({"shape": "circle", "center": [4.9, 0], "radius": 0.2}, "arena"),
        ({"shape": "triangle", "center": [0, 0], "radius": 0.2}, "shape"),
    ],
)
def test_bad_obstacles_name_the_field(entry, field):
    with pytest.raises(ValueError, match=field):
        Layout.from_dict({"obstacles": [entry]})


def test_bad_layout_files_name_the_file(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="broken.json"):
        Layout.load(broken)
    with pytest.raises(FileNotFoundError, match="missing.json"):
        Layout.load(tmp_path / "missing.json")
    odd = tmp_path / "odd.json"
    odd.write_text(json.dumps({"obstacles": [], "goal": [9.0, 0.0]}))
    with pytest.raises(ValueError, match="goal"):
        Layout.load(odd)


@pytest.mark.parametrize(
    "layout, message",
    [
        (
            Layout(ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5)]), start=(0.1, 0.0), goal=(4.0, 4.0)),
            "start .* lies inside obstacle 0",
        ),
        (
            Layout(ObstacleSchedule([Obstacle.circle((0.0, 0.0), 0.5)]), start=(0.53, 0.0), goal=(4.0, 4.0)),
            r"start .* lies 0.030 m from obstacle 0.*radius 0.05",
        ),
        (
            Layout(ObstacleSchedule([Obstacle.box((1.0, 0.0), (0.5, 0.5))]), start=(-1.0, 0.0), goal=(1.0, 0.0)),
            "goal .* inside static obstacle 0",
        ),
    ],
)
def test_a_start_or_goal_inside_an_obstacle_is_refused(layout, message):
    with pytest.raises(ValueError, match=message):
        envs.load("point_mass", "static", task_kwargs={"layout": layout})


def test_a_goal_inside_a_moving_obstacle_is_allowed():
    layout = Layout(
        ObstacleSchedule([Obstacle.circle((1.0, 0.0), 0.5, velocity=(1.0, 0.0))]), start=(-2.0, 0.0), goal=(1.0, 0.0)
    )
    envs.load("point_mass", "dynamic", task_kwargs={"layout": layout}).reset()


def test_layout_files_with_the_wrong_shape_say_so(tmp_path):
    path = tmp_path / "layout.json"
    path.write_text(json.dumps({"obstacles": {"shape": "circle", "center": [0, 0], "radius": 0.3}}))
    with pytest.raises(ValueError, match="'obstacles' must be a list of obstacle objects, got dict"):
        Layout.load(path)
    path.write_text(json.dumps([{"shape": "circle"}]))
    with pytest.raises(ValueError, match="a layout is a JSON object"):
        Layout.load(path)


def test_a_layout_with_no_room_for_a_start_blames_the_layout():
    crowded = [Obstacle.box((x, y), (0.45, 0.45)) for x in np.arange(-4.0, 4.1, 2.0) for y in np.arange(-4.0, 4.1, 2.0)]
    env = envs.load(
        "point_mass", "static", task_kwargs={"layout": Layout(ObstacleSchedule(crowded), goal=(4.9, 4.9)), "random": 0}
    )
    with pytest.raises(ValueError, match="the layout leaves no room for a start.*give the layout a 'start'"):
        env.reset()


MOVING_BOX = Obstacle.box((-2.0, 0.0), (0.2, 0.4), velocity=(1.0, 0.0))


STILL_CIRCLE = Obstacle.circle((1.0, 1.0), 0.3)


def _layout(*obstacles: Obstacle) -> Layout:
    return Layout(ObstacleSchedule(obstacles), start=(0.0, -3.0), goal=(3.0, 3.0))


@pytest.mark.parametrize(
    "scenario, obstacles, message",
    [
        ("static", (STILL_CIRCLE, MOVING_BOX), r"obstacle 1 .*moves, but scenario 'static' has no moving.*dynamic"),
        ("empty", (MOVING_BOX,), r"obstacle 0 .*moves, but scenario 'empty' has no moving.*--scenario dynamic"),
        ("empty", (STILL_CIRCLE,), r"obstacle 0 .*scenario 'empty', which has no obstacles.*--scenario static"),
    ],
)
def test_a_layout_may_not_hold_obstacles_its_scenario_never_draws(scenario, obstacles, message):
    with pytest.raises(ValueError, match=message):
        envs.load("point_mass", scenario, task_kwargs={"layout": _layout(*obstacles)})


def test_a_layout_decides_the_obstacles_where_its_scenario_has_them():
    for scenario, obstacles in (("static", (STILL_CIRCLE,)), ("dynamic", (STILL_CIRCLE, MOVING_BOX)), ("empty", ())):
        observation = envs.load("point_mass", scenario, task_kwargs={"layout": _layout(*obstacles)}).reset().observation
        assert observation["obstacle_mask"].sum() == len(obstacles)  # not the scenario's 10 or 14


def test_the_rule_reads_the_scenarios_counts_not_its_name():
    only_moving = Scenario("patrol", moving_circles=1)
    _layout(MOVING_BOX).check_scenario(only_moving)
    with pytest.raises(ValueError, match="scenario 'calm' has no moving"):
        _layout(MOVING_BOX).check_scenario(Scenario("calm", static_boxes=1))


def test_the_video_command_refuses_a_moving_layout_in_a_static_scenario(tmp_path, capsys):
    path = tmp_path / "layout.json"
    _layout(MOVING_BOX).save(path)
    out = tmp_path / "v.mp4"
    code = main(["video", "--scenario", "static", "--layout", str(path), "--out", str(out), "--steps", "2"])
    assert code != 0 and not out.exists()
    assert "--scenario dynamic" in capsys.readouterr().err
    assert json.loads(path.read_text())["obstacles"][0]["velocity"] == [1.0, 0.0]
