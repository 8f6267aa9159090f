"""The Car of examples/car: Safety-Gymnasium's published file, unmodified, as a ground robot.

The file comes from the `safety-gymnasium` wheel (`pip download --no-deps`, nothing installed),
or from `SAFEDIFF_CAR_XML`; without network and without either, these tests are skipped.
"""

import hashlib
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import envs
from envs import Obstacle, Outcome
from envs.exploration import acting_range
from envs.rollout import Rollouts
from envs.scene import build_model
from safediff.config import DataConfig
from safediff.data.coverage import coverage
from safediff.data.dataset import collect

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "car"))
from safediff_car import SPEC, files  # noqa: E402
from robots import drive, standing  # noqa: E402

FORWARD = np.array([0.0, -1.0])  # the Car's front bumper is on its -y side


@pytest.fixture(scope="module")
def car(tmp_path_factory) -> envs.RobotSpec:
    path = files.car_file()
    if not path.is_file():
        try:
            path = files.fetch(tmp_path_factory.mktemp("car") / "car.xml")
        except (RuntimeError, OSError) as error:
            pytest.skip(f"Safety-Gymnasium's car.xml is not at hand and cannot be downloaded: {error}")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    spec = envs.register(SPEC if path == SPEC.scene else _renamed(SPEC, path))
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest  # the file is left as published
    return spec


def _renamed(spec: envs.RobotSpec, path: Path) -> envs.RobotSpec:
    """The example's spec on a file fetched by the test, under a name of its own."""
    return replace(spec, name="car_fetched", title="CarFetched", scene=path)


def _alone(car: envs.RobotSpec, *obstacles: Obstacle):
    return standing(car, *obstacles, goal=(2.0, 2.0))


def test_the_car_is_a_ground_robot_measured_from_its_file(car):
    assert car.ground is not False and 0.2 < car.radius < 0.23  # the wheels' outer corners: 0.216 m


def test_at_rest_with_zero_action_the_car_stays_put(car):
    env = _alone(car)
    start = env.physics.robot_position().copy()
    start_height = env.physics.named.data.qpos["agent"][2]
    positions, heights = drive(env, np.zeros(2), 50)  # 5 s
    assert np.abs(positions - start).max() < 1e-4  # no drift (measured 4e-5 m)
    assert np.abs(heights - start_height).max() < 1e-5  # no bounce (measured 3e-7 m)
    assert env.task.outcome is None  # resting on the floor ends nothing


def test_driving_both_wheels_moves_the_car_forward(car):
    env = _alone(car)
    positions, heights = drive(env, np.ones(2), 10)  # 1 s
    assert positions[-1] @ FORWARD > 0.4  # measured 0.74 m (top speed 0.78 m/s)
    assert abs(positions[-1] @ np.array([1.0, 0.0])) < 0.1
    backwards, _ = drive(_alone(car), -np.ones(2), 10)
    assert backwards[-1] @ FORWARD < -0.4  # measured 0.50 m back


def test_touching_the_floor_never_ends_an_episode_and_touching_an_obstacle_does(car):
    env = _alone(car)
    drive(env, np.array([1.0, -1.0]), car.episode_steps)  # turning on the spot for a whole episode
    assert env.task.outcome is Outcome.TIMEOUT
    env = _alone(car, Obstacle.circle(0.8 * FORWARD, 0.1))
    positions, _ = drive(env, np.ones(2), car.episode_steps)
    assert env.task.outcome is Outcome.COLLISION
    assert 0.4 < positions[-1] @ FORWARD < 0.55  # the bumper, 0.175 m ahead, meets the post's edge at 0.7 m: 0.526 m


def test_the_oracles_rollouts_of_the_car_equal_stepping_its_environment_through_contact(car):
    """The oracle plans through the Car's own model: its rollouts, wheels on the floor all along,
    give the states the environment steps to, bit for bit."""
    env = _alone(car)
    actions = car.actions.sample(np.random.RandomState(0), (2, 8))
    paths = Rollouts(env.physics).run(env.physics.snapshot(), actions)
    stepped = [env.physics.robot_state()]
    for action in actions[1]:
        env.step(action)
        stepped.append(env.physics.robot_state())
    np.testing.assert_array_equal(paths.states[1], np.array(stepped))


def test_the_cars_data_are_drawn_where_its_wheels_act_and_its_recipe_moves_it(car):
    low, high = acting_range(build_model(car, envs.ObstaclePool(0, 0)))
    np.testing.assert_array_equal(np.stack([low, high]), np.stack(car.actions.bounding_box))
    moved = {}
    for name, recipe in [("own", car.exploration), ("independent", replace(car.exploration, common=0.0))]:
        config = DataConfig(trajectories=96, parallel=96, threads=1, exploration=recipe)
        moved[name] = coverage(collect(car, config, car.horizon, seed=1000, progress=False), car)
    assert not moved["own"].warnings
    # 300 trajectories of each gave medians of 0.548 and 0.247 m (docs/robots.md): a ratio of 2.2
    assert moved["own"].displacement_median > 1.5 * moved["independent"].displacement_median
