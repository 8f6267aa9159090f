"""The oracle through MuJoCo itself: rollouts of an episode's own model (`envs.rollout`), the
cost-to-go around the static obstacles, and the planner that plans through both."""

import numpy as np
import pytest

import envs
from envs import Obstacle, ObstacleSchedule
from envs.rollout import Paths, Rollouts
from safediff.planning import OracleSettings, PlannerConfig
from safediff.planning.cost_to_go import DistanceField
from safediff.planning.mppi import OracleMPC

STEPS = 12


def _stepped(env, actions: np.ndarray) -> tuple[np.ndarray, list[float], list[float]]:
    """The robot's states after each control step of `actions` (H, A) from now, the time then and the
    substeps' clearance the environment measured, until the episode ends."""
    physics = env.physics
    states, times, clearances = [physics.robot_state()], [physics.data.time], []
    for action in actions:
        time_step = env.step(action)
        states.append(physics.robot_state())
        times.append(physics.data.time)
        clearances.append(physics.substep_clearance)
        if time_step.last():
            break
    return np.array(states), times, clearances


@pytest.mark.parametrize("obstacles", ["tracked", "ignored"])
@pytest.mark.parametrize("robot", ["point_mass", "quadrotor2d"])
def test_rollouts_equal_stepping_the_environment(robot, obstacles):
    """The states at every control step bit for bit, the times, and the positions at every substep
    (through the clearance the environment measures over them), for actions partly outside the set."""
    spec = envs.ROBOTS[robot]
    env = envs.load(robot, "dynamic", task_kwargs={"random": 2})
    env.reset()
    actions = spec.actions.sample(np.random.RandomState(0), (3, STEPS))
    actions[:, ::3] *= 1.5  # outside the set: projected as the task projects
    paths = Rollouts(env.physics, obstacles=obstacles).run(env.physics.snapshot(), actions)
    assert paths.states.shape == (3, STEPS + 1, spec.state_dim)
    states, times, clearances = _stepped(env, actions[1])
    assert env.task.outcome is None and len(states) == STEPS + 1  # no contact: "ignored" holds as well
    np.testing.assert_array_equal(paths.states[1], states)
    n = len(paths.times) // STEPS
    np.testing.assert_array_equal(paths.times[::n], times)
    schedule = env.physics.schedule
    for k, clearance in enumerate(clearances):
        between = slice(k * n + 1, (k + 1) * n + 1)
        found = schedule.signed_distance(paths.positions[1, between], paths.times[between]).min() - spec.radius
        assert found == clearance


def test_tracked_obstacles_touch_the_robot_as_in_the_episode():
    """A box sweeps into a point mass at rest: with the obstacles tracked the rollout is the
    episode's, contact and all; with them ignored it is the robot's without the push."""
    wall = Obstacle.box((2.0, 0.0), (0.3, 1.0), velocity=(-2.0, 0.0))
    layout = envs.Layout(ObstacleSchedule([wall, Obstacle.circle((-3.0, 3.0), 0.3)]), start=(0.0, 0.0), goal=(4, 4))
    env = envs.load("point_mass", "dynamic", task_kwargs={"layout": layout})
    env.reset()
    actions = np.zeros((1, 20, 2))
    snapshot = env.physics.snapshot()
    tracked, ignored = (Rollouts(env.physics, obstacles=o).run(snapshot, actions) for o in ("tracked", "ignored"))
    states, _, _ = _stepped(env, actions[0])
    assert env.task.outcome is envs.Outcome.COLLISION
    np.testing.assert_array_equal(tracked.states[0, : len(states)], states)
    assert not np.allclose(ignored.states[0, len(states) - 1], states[-1])


def test_rollouts_refuse_actions_of_the_wrong_shape():
    env = envs.load("point_mass", "empty", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(N, H, 2\)"):
        Rollouts(env.physics).run(env.physics.snapshot(), np.zeros((4, 2)))


def test_the_cost_to_go_is_the_straight_distance_in_the_open():
    goal = np.array([0.3, -0.2])
    field = DistanceField.around(goal, ObstacleSchedule([], 1.0), 0.3, 1.0, cells=10)
    axis = np.linspace(-1.0, 1.0, 11)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1)
    np.testing.assert_allclose(field.values, np.linalg.norm(grid - goal, axis=-1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(field(grid), field.values, rtol=0, atol=1e-12)  # the lookup at the grid points
    between = np.array([[0.55, 0.05], [-0.93, 0.71]])
    np.testing.assert_allclose(field(between), np.linalg.norm(between - goal, axis=-1), atol=0.02)  # a tenth of a cell


def test_the_cost_to_go_routes_around_a_wall():
    """Behind a wall the cost-to-go is the way around it (over its enlarged corners), not the straight
    line through it; the straight line still holds where the goal is in sight."""
    wall = ObstacleSchedule([Obstacle.box((0.0, 0.0), (0.2, 2.0))], 3.0)
    field = DistanceField.around(np.array([2.0, 0.0]), wall, 0.3, 3.0, cells=60)
    around = 2 * np.hypot(1.5, 2.3) + 1.0  # to (-0.5, 2.3), across to (0.5, 2.3), down to the goal
    assert around * 0.98 < field(np.array([-2.0, 0.0])) < around * 1.02
    assert field(np.array([1.0, 1.0])) == pytest.approx(np.hypot(1.0, 1.0), abs=1e-3)
    assert np.isfinite(field.values).all()  # inside the wall too: a sample that strays in knows the way out


def test_an_obstacle_around_the_goal_is_left_out_of_the_cost_to_go():
    """A goal inside an obstacle's enlargement is reached from inside it: the way there is straight."""
    near = ObstacleSchedule([Obstacle.circle((0.0, 0.4), 0.2)], 2.0)
    field = DistanceField.around(np.array([0.0, 0.0]), near, 0.3, 2.0, cells=20)
    assert field(np.array([0.0, 1.5])) == pytest.approx(1.5, abs=1e-9)


@pytest.mark.parametrize(
    "obstacle, behind",
    [(Obstacle.circle((0.0, 0.4), 0.2), (0.0, 1.0)), (Obstacle.box((0.3, 0.4), (0.2, 0.2)), (0.8, 1.0))],
)
def test_an_obstacle_around_the_goal_shrunk_leaves_the_goal_outside_and_the_way_around_it(obstacle, behind):
    """The goal lies inside the obstacle's enlargement, beside it (for the box, off its corner):
    shrunk, the obstacle keeps out of the field all but the goal, and the way from behind it runs
    around it, longer than the straight line that dropping it gives."""
    near = ObstacleSchedule([obstacle], 2.0)
    goal, behind = np.array([0.0, 0.0]), np.array(behind)  # grid points, where the field is exact
    dropped = DistanceField.around(goal, near, 0.3, 2.0, cells=40)
    shrunk = DistanceField.around(goal, near, 0.3, 2.0, cells=40, goal_obstacles="shrunk")
    assert dropped(behind) == pytest.approx(np.linalg.norm(behind), abs=1e-9)
    assert shrunk(behind) > np.linalg.norm(behind) * 1.05
    assert shrunk(goal) == pytest.approx(0.0, abs=1e-9)  # the goal itself is outside the shrunk obstacle
    with pytest.raises(ValueError, match="unknown goal_obstacles 'kept'"):
        DistanceField.around(goal, near, 0.3, 2.0, goal_obstacles="kept")


def test_the_cost_to_go_with_an_edge_margin_keeps_the_way_off_the_edge():
    """A box leaves a passage along the arena's edge narrower than the margin: the field without an
    edge margin takes it, with one it goes over the box (the lengths of both ways, within the
    stencil's 2.7 %); a goal inside the band is still reached (the band dropped or shrunk for it)."""
    box = ObstacleSchedule([Obstacle.box((0.0, -1.5), (0.6, 0.15))], 2.0)  # enlarged down to y = -1.95
    start, goal = np.array([-1.5, -1.7]), np.array([1.5, -1.7])
    under = 2 * np.hypot(0.6, 0.3) + 1.8  # down to the edge, along it past the box, up to the goal
    over = 2 * np.hypot(0.6, 0.65) + 1.8  # up to the enlarged box's corner, across, down to the goal
    along = DistanceField.around(goal, box, 0.3, 2.0, cells=40)
    kept_off = DistanceField.around(goal, box, 0.3, 2.0, cells=40, edge_margin=0.2)
    assert under * 0.98 < along(start) < under * 1.03
    assert over * 0.98 < kept_off(start) < over * 1.03
    in_band = np.array([1.5, -1.9])
    for goal_obstacles in ("dropped", "shrunk"):
        field = DistanceField.around(in_band, box, 0.3, 2.0, cells=40, goal_obstacles=goal_obstacles, edge_margin=0.2)
        assert field(in_band) == pytest.approx(0.0, abs=1e-9)
        assert np.isfinite(field.values).all()


def _run(env, planner) -> envs.Outcome:
    observation, time_step = env.reset().observation, None
    while time_step is None or not time_step.last():
        time_step = env.step(planner.act([observation])[0])
        observation = time_step.observation
        assert planner.last.plans.shape[2] == planner.horizon
    return env.task.outcome


def test_the_oracle_leaves_a_cup_that_opens_away_from_the_goal():
    """Inside a U whose floor faces the goal, every step toward the goal ends at the floor: a
    straight-line cost stalls there; the cost-to-go leads out of the U and around it."""
    cup = [
        Obstacle.box((0.6, 0.0), (0.15, 1.6)),
        Obstacle.box((-0.8, 1.5), (1.3, 0.15)),
        Obstacle.box((-0.8, -1.5), (1.3, 0.15)),
    ]
    layout = envs.Layout(ObstacleSchedule(cup), start=(-0.3, 0.0), goal=(3.0, 0.0))
    env = envs.load("point_mass", "static", task_kwargs={"layout": layout})
    config = PlannerConfig(method="oracle", oracle=OracleSettings(oracle_samples=16, oracle_horizon=1.0))
    planner = OracleMPC(envs.ROBOTS["point_mass"], config, [0])
    planner.bind([env])
    assert _run(env, planner) is envs.Outcome.SUCCESS


def test_the_oracle_refuses_to_act_without_the_episodes_environments():
    """It plans through each episode's physics: without `bind` (a Policy, a Gymnasium loop) it says so."""
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 0})
    observation = env.reset().observation
    planner = OracleMPC(envs.ROBOTS["point_mass"], PlannerConfig(method="oracle"), [0])
    with pytest.raises(ValueError, match=r"method 'oracle' plans through each episode's own MuJoCo physics.*bind"):
        planner.act([observation])
    with pytest.raises(ValueError, match="one environment per episode: 2 for 1 seeds"):
        planner.bind([env, env])
    other = envs.load("point_mass", "dynamic", task_kwargs={"random": 1})
    other.reset()
    planner.bind([other])
    with pytest.raises(ValueError, match="bound environment is not where its observation says"):
        planner.act([observation])


def test_rollouts_on_threads_equal_those_on_the_calling_thread():
    env = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 2})
    env.reset()
    actions = envs.ROBOTS["quadrotor2d"].actions.sample(np.random.RandomState(1), (6, 5))
    alone, threaded = (Rollouts(env.physics, threads=t).run(env.physics.snapshot(), actions) for t in (0, 2))
    np.testing.assert_array_equal(threaded.states, alone.states)
    np.testing.assert_array_equal(threaded.positions, alone.positions)


def test_the_oracle_tells_unsafe_steps_from_those_that_end_the_episode():
    """Inside the margin, near the arena's edge or faster than the state set allows is unsafe; the
    robot's body touching an obstacle or leaving the arena ends the episode (and is unsafe too)."""
    robot = envs.ROBOTS["point_mass"]  # radius 0.05, the margin 0.2: the circle's body reach 0.55, unsafe 0.75
    planner = OracleMPC(robot, PlannerConfig(method="oracle"), [0])
    schedule = ObstacleSchedule([Obstacle.circle((0.0, 2.0), 0.5)], robot.arena)
    places = {
        "fast": (0.0, 0.0),
        "in margin": (0.0, 1.3),
        "touching": (0.0, 1.7),
        "edge": (4.9, 0.0),
        "out": (5.1, 0.0),
    }
    states = np.zeros((len(places), 2, 4))
    states[:, 1, [0, 2]] = list(places.values())
    states[0, 1, 1] = 6.0  # vx beyond its bound of 5 m/s
    positions = np.repeat(states[..., [0, 2]], [1, 2], axis=1)  # two substeps at the step's position
    paths = Paths(states, positions, np.array([0.0, 0.05, 0.1]))
    unsafe, ending = planner._violations(schedule, paths)
    assert dict(zip(places, unsafe[:, 0].tolist())) == dict.fromkeys(places, True)
    assert dict(zip(places, ending[:, 0].tolist())) == {
        "fast": False,
        "in margin": False,
        "touching": True,
        "edge": False,
        "out": True,
    }
