"""Lengths written for the paper's ±5 m arena (the goal radius, the data's goal radius, the planner's
margin) scale with a robot's arena as its scenarios do; the paper's robots keep the paper's numbers."""

import pytest

import envs
from safediff.config import DataConfig
from safediff.data.dataset import collect
from safediff.planning import PlannerConfig
from robots import ROVER


@pytest.mark.parametrize("name", ["point_mass", "quadrotor2d"])
def test_the_paper_robots_keep_the_papers_goal_radius_and_margin_exactly(name):
    robot = envs.robot_spec(name)
    assert robot.length_scale == 1.0
    assert envs.goal_radius_of(robot) == 0.5 and PlannerConfig().margin_for(robot) == 0.2
    assert envs.load(name, "dynamic", task_kwargs={"random": 0}).task.goal_radius == 0.5


def test_a_robot_in_a_smaller_arena_gets_every_length_scaled_with_it(tmp_path):
    with pytest.warns(envs.SaturationWarning):  # the rover's motors: beside the point here
        robot = envs.register(ROVER.spec(tmp_path, "rover_scaled"))
    scale = robot.arena / 5.0  # its ±2 m arena against the paper's ±5 m
    assert envs.goal_radius_of(robot) == pytest.approx(0.5 * scale)
    assert PlannerConfig().margin_for(robot) == pytest.approx(0.2 * scale)
    task = envs.load(robot.name, "empty", task_kwargs={"random": 0}).task
    assert task.goal_radius == pytest.approx(0.5 * scale)
    assert envs.load(robot.name, "empty", task_kwargs={"random": 0, "goal_radius": 0.7}).task.goal_radius == 0.7
    dataset = collect(robot, DataConfig(trajectories=4, parallel=8, max_length=20), 8, seed=0, progress=False)
    assert dataset.metadata["goal_radius"] == pytest.approx(0.2 * scale)
