"""How episodes end: contact-based collisions (static, moving, between control steps), leaving
the arena, success, timeout."""

import dm_env
import numpy as np
import pytest

import envs
from envs import Layout, Obstacle, ObstacleSchedule, Outcome
from helpers import push, run_until_done


def _env(robot: str, obstacles=(), start=(0.0, 0.0), goal=(4.0, 4.0), **task_kwargs):
    layout = Layout(ObstacleSchedule(obstacles, envs.ROBOTS[robot].arena), start=start, goal=goal)
    return envs.load(robot, "dynamic", task_kwargs={"layout": layout, "random": 0, **task_kwargs})


def _scale(robot: str) -> float:
    """The robot's lengths against the paper's arena (`RobotSpec.length_scale`): the layouts below are
    written for the paper's ±5 m."""
    return envs.ROBOTS[robot].length_scale


def test_driving_into_a_static_obstacle_is_a_collision(robot_name):
    action, direction = push(robot_name)
    scale = _scale(robot_name)
    obstacle = Obstacle.circle(2.0 * scale * direction, 0.3 * scale)
    env = _env(robot_name, [obstacle], goal=scale * (-4 * direction + [0.5, 0.5]))
    time_step = run_until_done(env, action)
    assert env.task.outcome is Outcome.COLLISION
    assert time_step.discount == 0.0


def test_standing_in_the_path_of_a_moving_obstacle_is_a_collision(robot_name):
    hover, scale = envs.ROBOTS[robot_name].actions.centre, _scale(robot_name)
    obstacle = Obstacle.box((3.0 * scale, 0.0), (0.2 * scale, 0.2 * scale), velocity=(-2.0 * scale, 0.0))
    env = _env(robot_name, [obstacle], goal=(-4.0 * scale, 4.0 * scale))
    run_until_done(env, hover)
    assert env.task.outcome is Outcome.COLLISION
    assert env.task.steps * envs.ROBOTS[robot_name].control_timestep < 2.0


def test_contact_between_control_steps_is_caught():
    """At 5 m/s the robot crosses a 0.1 m wall between two control steps; the substeps see it."""
    robot = envs.ROBOTS["point_mass"]
    # From rest at x = -2 with a = 5 m/s^2: x(1.0 s) = 0.5 and x(1.1 s) = 1.025, so the wall at
    # x = 0.75 is 0.2 m clear of the robot at both control steps around the crossing.
    wall = Obstacle.box((0.75, 0.0), (0.05, 0.5))
    env = _env("point_mass", [wall], start=(-2.0, 0.0), goal=(-4.0, 4.0))
    run_until_done(env, np.array([5.0, 0.0]))
    assert env.task.outcome is Outcome.COLLISION
    assert env.task.steps == 11  # found within the step from x = 0.5 to where x = 1.025 would be
    assert 0.75 - 0.05 - 0.5 > robot.radius and 1.025 - (0.75 + 0.05) > robot.radius


def test_leaving_the_arena_is_out_of_bounds(robot_name):
    action, direction = push(robot_name)
    env = _env(robot_name, goal=_scale(robot_name) * (-4 * direction + [0.5, 0.5]))
    time_step = run_until_done(env, action)
    assert env.task.outcome is Outcome.OUT_OF_BOUNDS
    assert np.max(np.abs(env.physics.robot_position())) > envs.ROBOTS[robot_name].arena
    assert time_step.discount == 0.0


def test_reaching_the_goal_is_success(robot_name):
    action, direction = push(robot_name)
    goal = 1.5 * _scale(robot_name) * direction
    env = _env(robot_name, goal=goal)
    time_step = run_until_done(env, action)
    assert env.task.outcome is Outcome.SUCCESS
    position = env.physics.robot_position()
    assert np.linalg.norm(position - goal) <= envs.goal_radius_of(envs.ROBOTS[robot_name])
    assert time_step.reward == pytest.approx(-np.sum((position - goal) ** 2))


def test_goal_radius_is_a_task_parameter():
    action, direction = push("point_mass")
    wide = _env("point_mass", goal=2.5 * direction, goal_radius=1.5)
    narrow = _env("point_mass", goal=2.5 * direction, goal_radius=0.2)
    run_until_done(wide, action)
    run_until_done(narrow, action)
    assert wide.task.steps < narrow.task.steps


def test_time_limit_is_a_truncation(robot_name):
    hover, scale = envs.ROBOTS[robot_name].actions.centre, _scale(robot_name)
    env = _env(robot_name, goal=(-4.0 * scale, 4.0 * scale), max_steps=5)
    time_step = run_until_done(env, hover)
    assert env.task.outcome is Outcome.TIMEOUT
    assert time_step.step_type == dm_env.StepType.LAST and time_step.discount == 1.0
    assert env.task.steps == 5


def test_default_episode_limits():
    assert envs.ROBOTS["point_mass"].episode_steps == 100
    assert envs.ROBOTS["quadrotor2d"].episode_steps == 200
    env = envs.load("point_mass", "empty", task_kwargs={"random": 0})
    assert env.task.max_steps == 100


def test_the_closest_approach_between_control_steps_is_measured():
    """At 4 m/s the point mass passes 0.3 m from a circle's centre at x = 0.2, halfway between two
    control steps (x = 0 and 0.4): the substeps see the 0.15 m clearance the control steps miss."""
    env = _env("point_mass", [Obstacle.circle((0.2, 0.3), 0.1)], start=(0.0, 0.0))
    env.reset()
    env.physics.set_robot_state(np.array([0.0, 4.0, 0.0, 0.0]))
    env.step(np.zeros(2))
    at_control_step = (
        env.physics.schedule.signed_distance(env.physics.robot_position(), env.physics.data.time).min() - 0.05
    )
    assert env.physics.substep_clearance == pytest.approx(0.3 - 0.1 - 0.05, abs=1e-9)
    assert at_control_step > 0.2
