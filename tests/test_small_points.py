"""The smaller points of issue 19: the layout/scenario rule, one meaning of --checkpoints, the
quadrotor's attitude in frames, Wilson error bars on the figures, rounded printing, --version."""

import json

import pytest

import envs
from envs import Layout, Obstacle, ObstacleSchedule, Scenario
from safediff.cli import main

MOVING_BOX = Obstacle.box((-2.0, 0.0), (0.2, 0.4), velocity=(1.0, 0.0))
STILL_CIRCLE = Obstacle.circle((1.0, 1.0), 0.3)


def _layout(*obstacles: Obstacle) -> Layout:
    return Layout(ObstacleSchedule(obstacles), start=(0.0, -3.0), goal=(3.0, 3.0))


# --- a layout decides the obstacles, of the kinds its scenario has ----------------------------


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
