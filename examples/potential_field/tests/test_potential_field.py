"""The potential field of examples/potential_field: what it drives, how it passes an obstacle, and its actions.

Run from the repository: `pytest examples/potential_field/tests -q` (installed or not).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

import envs
from envs import Layout, Obstacle, ObstacleSchedule
from envs import quadrotor2d

EXAMPLES = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(EXAMPLES / "potential_field"))
sys.path.insert(0, str(EXAMPLES / "unicycle"))
from safediff_potential_field import GAINS, PotentialField, QuadrotorDrive  # noqa: E402
from safediff_unicycle import SPEC as UNICYCLE  # noqa: E402

ROBOTS = ("point_mass", "quadrotor2d")


def test_it_refuses_a_robot_it_cannot_drive():
    with pytest.raises(ValueError, match=r"only the robots \['point_mass', 'quadrotor2d'\].*not 'unicycle'"):
        PotentialField().reset(UNICYCLE, [0])


def test_act_before_reset_is_refused():
    with pytest.raises(RuntimeError, match="reset"):
        PotentialField().act([{}], [0])


def test_the_quadrotor_drive_reads_the_paper_s_model_from_the_mjcf():
    """Equation 22: m xdd = -T sin(theta), m zdd = T cos(theta) - m g, I thetadd = (T1 - T2) d."""
    drive = QuadrotorDrive(envs.robot_spec("quadrotor2d"), GAINS["quadrotor2d"])
    assert drive.mass == pytest.approx(quadrotor2d.MASS)
    assert drive.pitch_inertia == pytest.approx(quadrotor2d.INERTIA)
    assert drive.side == -1.0
    np.testing.assert_allclose(drive.gravity, [0.0, -quadrotor2d.GRAVITY])
    np.testing.assert_allclose(drive.lift, [[1.0, 1.0], [quadrotor2d.ARM, -quadrotor2d.ARM]], atol=1e-9)


def _episode(robot: str, layout: Layout) -> envs.Outcome:
    """One episode of the field on `layout` (static scenario), stepped to its end."""
    env = envs.load(robot, "dynamic" if layout.obstacles.moving.any() else "static", task_kwargs={"layout": layout})
    planner = PotentialField()
    planner.reset(envs.robot_spec(robot), [0])
    step = env.reset()
    while not step.last():
        step = env.step(planner.act([step.observation], [0])[0])
    return env.task.outcome


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize(
    "obstacle",
    [
        Obstacle.circle((0.0, 0.0), 0.6),
        Obstacle.box((0.0, 0.0), (0.3, 0.8)),
        Obstacle.circle((2.5, 0.0), 0.4, (-1.0, 0)),
    ],
    ids=["circle", "box", "oncoming"],
)
def test_it_goes_around_an_obstacle_between_start_and_goal(robot, obstacle):
    """The obstacle sits (or comes) on the straight line from start to goal, where the plain field's
    attraction and push cancel: the field must pass it, not stop at it or touch it."""
    spec = envs.robot_spec(robot)
    start, goal = (-3.0, 0.0), (3.0, 0.0)
    if spec.plane[1] == 2:  # the quadrotor's plane: the line is level, gravity across it
        start, goal = (-3.0, 1.0), (3.0, 1.0)
        obstacle = Obstacle(obstacle.shape, (obstacle.center[0], 1.0), obstacle.size, obstacle.velocity)
    layout = Layout(ObstacleSchedule([obstacle], spec.arena), start, goal)
    assert _episode(robot, layout) == envs.Outcome.SUCCESS


def _observations(robot: envs.RobotSpec, count: int, random: np.random.RandomState) -> list[dict]:
    """Observations anywhere in the state set, with 0 to 14 obstacles of both shapes, some moving, some close."""
    observations = []
    slots = envs.ObstaclePool().boxes + envs.ObstaclePool().circles
    for _ in range(count):
        state = robot.random_state(random)
        position = state[list(robot.position_indices)]
        used = random.randint(0, slots + 1)
        mask = (np.arange(slots) < used).astype(float)
        centres = position + random.uniform(-1.5, 1.5, (slots, 2))
        observations.append(
            {
                "state": state,
                "goal": random.uniform(-robot.arena, robot.arena, 2),
                "obstacle_position": centres * mask[:, None],
                "obstacle_velocity": random.uniform(-2.5, 2.5, (slots, 2)) * mask[:, None],
                "obstacle_size": np.repeat(random.uniform(0.05, 0.25, (slots, 1)), 2, axis=1) * mask[:, None],
                "obstacle_is_box": (random.rand(slots) < 0.5) * mask,
                "obstacle_mask": mask,
            }
        )
    return observations


@pytest.mark.parametrize("robot", ROBOTS)
def test_actions_stay_in_the_action_set_and_a_batch_acts_as_its_episodes_one_by_one(robot):
    spec = envs.robot_spec(robot)
    observations = _observations(spec, 64, np.random.RandomState(0))
    planner = PotentialField()
    planner.reset(spec, range(len(observations)))
    together = planner.act(observations, list(range(len(observations))))
    plans = planner.plans.copy()
    assert together.shape == (len(observations), spec.action_dim) and np.all(np.isfinite(together))
    assert spec.actions.contains(together).all()
    assert plans.shape == (len(observations), 2, 2)
    np.testing.assert_array_equal(
        plans[:, 0], np.stack([o["state"][list(spec.position_indices)] for o in observations])
    )
    for e, observation in enumerate(observations):
        np.testing.assert_allclose(planner.act([observation], [e])[0], together[e], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(planner.plans[0], plans[e], rtol=1e-12, atol=1e-12)
