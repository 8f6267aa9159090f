"""The action noise of offline data (`envs.exploration`), the controls where actuators act, and
what a dataset covers (`safediff.data.coverage`)."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

import envs
from envs.exploration import Exploration, acting_range, pink_noise
from safediff.config import DataConfig
from safediff.data.coverage import coverage
from safediff.data.dataset import Dataset, collect
from robots import ROVER

BOX = envs.ActionSet.box([-1.0, -2.0], [1.0, 2.0])


def _draws(recipe: Exploration, steps: int, count: int = 64, seed: int = 0) -> np.ndarray:
    """(count, steps, 2) actions of BOX, every trajectory begun at step 0."""
    noise = recipe.noise(BOX, count, steps, np.random.RandomState(seed))
    noise.restart(np.arange(count))
    return np.stack([noise.draw() for _ in range(steps)], axis=1)


def test_held_actions_are_constant_over_each_hold_and_change_between_holds():
    actions = _draws(Exploration("held", hold=4), steps=12)
    holds = actions.reshape(64, 3, 4, 2)
    assert np.all(holds == holds[:, :, :1])
    assert np.all(holds[:, 1:, 0] != holds[:, :-1, 0])  # a fresh uniform draw: equal with probability 0
    assert BOX.contains(actions).all()


def test_a_restarted_trajectory_draws_afresh_and_the_others_keep_their_hold():
    noise = Exploration("held", hold=10).noise(BOX, 2, 20, np.random.RandomState(0))
    noise.restart(np.arange(2))
    first = noise.draw()
    noise.restart(np.array([1]))
    second = noise.draw()
    assert np.array_equal(second[0], first[0]) and not np.array_equal(second[1], first[1])


def _spectral_slope(sequences: np.ndarray) -> float:
    """The slope of log power over log frequency, the mean term left out."""
    power = np.mean(np.abs(np.fft.rfft(sequences, axis=-1)) ** 2, axis=0)[1:]
    return np.polyfit(np.log(np.fft.rfftfreq(sequences.shape[-1])[1:]), np.log(power), 1)[0]


def test_pink_noise_has_unit_variance_and_a_spectrum_falling_as_one_over_frequency():
    sequences = pink_noise(np.random.RandomState(0), (400,), 1024)
    # over seeds 0-39 the variance of such a draw spread by 0.009 and the slope by 0.002: 5 spreads
    assert sequences.var() == pytest.approx(1.0, abs=0.045)
    assert _spectral_slope(sequences) == pytest.approx(-1.0, abs=0.01)
    assert _spectral_slope(np.random.RandomState(0).normal(size=(400, 1024))) == pytest.approx(0.0, abs=0.01)


def test_ornstein_uhlenbeck_actions_are_correlated_over_their_correlation_time():
    actions = _draws(Exploration("ou", correlation=10.0, scale=0.3), steps=400, count=200)
    unit = actions[..., 0]  # BOX's first entry spans [-1, 1]: the unit coordinate itself
    lagged = [np.corrcoef(unit[:, 100:-lag].ravel(), unit[:, 100 + lag :].ravel())[0, 1] for lag in (1, 10)]
    # over seeds 0-19 these estimates spread by 0.0025 and 0.012: 5 spreads
    assert lagged[0] == pytest.approx(np.exp(-1 / 10), abs=0.0125)
    assert lagged[1] == pytest.approx(np.exp(-1), abs=0.06)


@pytest.mark.parametrize("recipe", ["pink", "ou"])
def test_shared_noise_correlates_the_controls_by_common_and_keeps_each_ones_statistics(recipe):
    square = envs.ActionSet.box([-1.0, -1.0], [1.0, 1.0])  # unit coordinates: no clipping at scale 0.3
    noise = Exploration(recipe, scale=0.3, common=0.8).noise(square, 200, 400, np.random.RandomState(0))
    noise.restart(np.arange(200))
    actions = np.stack([noise.draw() for _ in range(400)], axis=1)
    between = np.corrcoef(actions[..., 0].ravel(), actions[..., 1].ravel())[0, 1]
    # 80 000 draws, correlated in time over about 10 steps: about 8 000 independent, a spread of
    # (1 - 0.8^2) / sqrt(8 000) = 0.004 in the correlation; 5 spreads
    assert between == pytest.approx(0.8, abs=0.02)
    # each control's scale kept (0.3 of its half-range); pink noise's variance spreads by 0.009 over seeds at
    # 5 times these draws (its own test), about 0.02 here: 10 % of the deviation is 20 % of the variance, 5 spreads
    assert actions.std() == pytest.approx(0.3, rel=0.1)
    independent = Exploration(recipe, scale=0.3).noise(square, 200, 400, np.random.RandomState(0))
    independent.restart(np.arange(200))
    drawn = np.stack([independent.draw() for _ in range(400)], axis=1)
    assert abs(np.corrcoef(drawn[..., 0].ravel(), drawn[..., 1].ravel())[0, 1]) < 0.02


def test_common_is_recorded_where_it_is_set_and_refused_where_it_means_nothing():
    assert "common" not in Exploration("ou").describe()  # records made before it existed still match
    assert Exploration.parse("ou,common=0.8").describe()["common"] == 0.8
    for recipe, common, said in [("held", 0.5, "correlates Gaussian noise"), ("ou", 1.0, r"in \[0, 1\)")]:
        with pytest.raises(ValueError, match=said):
            Exploration(recipe, common=common)


@pytest.mark.parametrize("recipe", ["uniform", "held", "pink", "ou"])
def test_every_recipe_is_seeded_and_stays_in_the_action_set(recipe):
    first, again = _draws(Exploration(recipe), 30), _draws(Exploration(recipe), 30)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, _draws(Exploration(recipe), 30, seed=1))
    assert BOX.contains(first).all()


def test_the_command_line_spelling_of_a_recipe_and_its_refusals():
    assert Exploration.parse("pink,scale=0.3") == Exploration("pink", scale=0.3)
    assert Exploration.parse("held,hold=5,controls=all") == Exploration("held", hold=5, controls="all")
    assert str(Exploration("ou", correlation=30.0)) == "ou,scale=0.5,correlation=30.0,controls=acting"
    for text, said in [("brown", "not one of"), ("held,hold=0", "hold must be"), ("held,speed=2", "NAME=VALUE")]:
        with pytest.raises(ValueError, match=said):
            Exploration.parse(text)


ACTUATORS = """
<mujoco>
  <worldbody>
    <body name="slider">
      <joint name="a" type="slide" axis="1 0 0"/>
      <joint name="b" type="slide" axis="0 1 0" actuatorfrcrange="-0.4 0.4"/>
      <joint name="c" type="slide" axis="0 0 1"/>
      <geom type="sphere" size="0.1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="forced" joint="a" gear="3" ctrlrange="-1 1" forcerange="-0.5 0.5"/>
    <motor name="joint_capped" joint="b" gear="2" ctrlrange="-1 1"/>
    <general name="gained" joint="c" gainprm="-4" ctrlrange="-1 1" forcerange="-1 1"/>
    <position name="position" joint="a" kp="10" ctrlrange="-1 1" forcerange="-0.1 0.1"/>
    <velocity name="velocity" joint="b" kv="10" ctrlrange="-2 2" forcerange="-0.1 0.1"/>
    <motor name="free" joint="c" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


def test_the_acting_range_of_motors_is_their_force_cap_over_their_gain_and_of_servos_their_ctrlrange():
    low, high = acting_range(mujoco.MjModel.from_xml_string(ACTUATORS))
    expected = [
        (-0.5, 0.5),  # forcerange over gain 1: the force is capped before the gear multiplies it
        (-0.2, 0.2),  # the joint's actuatorfrcrange over gear 2 times gain 1
        (-0.25, 0.25),  # forcerange over |gain| 4 (a negative gain turns the range round)
        (-1.0, 1.0),  # a position servo: its control is a setpoint, over its whole ctrlrange
        (-2.0, 2.0),  # a velocity servo likewise
        (-1.0, 1.0),  # a motor without a force limit
    ]
    assert np.allclose(np.stack([low, high], axis=1), expected)


def test_registering_a_robot_whose_action_set_saturates_its_motors_warns_with_the_numbers(tmp_path):
    with pytest.warns(envs.SaturationWarning, match=r"95% of uniform controls .*left acts within \[-0.05, 0.05\]"):
        envs.register(ROVER.spec(tmp_path, "rover_saturated"))


def test_the_paper_robots_default_recipe_is_the_papers_uniform_actions_and_records_nothing_new():
    robot = envs.robot_spec("point_mass")
    config = DataConfig(trajectories=20, parallel=16)
    default = collect(robot, config, horizon=8, seed=3, progress=False)
    papers = collect(robot, replace(config, exploration=Exploration("uniform", controls="all")), 8, 3, False)
    for name in ("states", "actions", "rewards", "goals", "lengths", "test"):
        assert np.array_equal(getattr(default, name), getattr(papers, name))
    assert default.metadata == papers.metadata and "exploration" not in default.metadata


def test_a_robot_is_collected_within_where_its_motors_act_and_the_dataset_records_the_recipe(tmp_path):
    with pytest.warns(envs.SaturationWarning):
        robot = envs.register(ROVER.spec(tmp_path, "rover_collected"))
    assert robot.exploration is None  # the default recipe
    dataset = collect(robot, DataConfig(trajectories=6, parallel=8, max_length=30), 8, seed=0, progress=False)
    assert np.abs(dataset.actions).max() <= 0.05 and np.abs(dataset.actions).max() > 0.04
    assert dataset.metadata["exploration"] == Exploration("held").describe()
    assert dataset.metadata["sampled_action_bounds"] == [[-0.05, -0.05], [0.05, 0.05]]
    path = dataset.save(tmp_path / "rover.npz")
    assert Dataset.load(path).metadata["exploration"]["recipe"] == "held"


def _dataset(robot: envs.RobotSpec, states: np.ndarray, actions: np.ndarray) -> Dataset:
    """Trajectories of equal length from (trajectories, steps, dim) arrays."""
    count, steps = states.shape[:2]
    lengths = np.full(count, steps)
    return Dataset(
        robot=robot.name,
        states=states.reshape(-1, robot.state_dim).astype(np.float32),
        actions=actions.reshape(-1, robot.action_dim).astype(np.float32),
        rewards=np.zeros(count * steps, dtype=np.float32),
        goals=np.zeros((count, 2), dtype=np.float32),
        starts=np.arange(count) * steps,
        lengths=lengths,
        test=np.arange(count) % 5 == 0,
        metadata={"robot": robot.name, "horizon": 20},
    )


def test_coverage_of_a_robot_that_stands_still_warns_that_the_planner_learns_to_stand_still():
    robot = envs.robot_spec("point_mass")
    random = np.random.RandomState(0)
    count, steps = 400, 40
    positions = random.uniform(-4, 4, size=(count, 1, 2)).repeat(steps, axis=1)
    states = np.zeros((count, steps, 4))
    states[..., [0, 2]] = positions
    found = coverage(_dataset(robot, states, random.uniform(-5, 5, size=(count, steps, 2))), robot)
    assert found.displacement_median == 0.0 and found.speed_median == 0.0
    assert max(found.explained) < 0.1  # nothing in a transition tells the control
    assert any("learns to stand still" in warning for warning in found.warnings)


def test_coverage_of_a_robot_driving_straight_at_top_speed_has_the_whole_reach_and_no_warning():
    robot = envs.robot_spec("point_mass")
    random = np.random.RandomState(0)
    count, steps, dt = 400, 40, robot.control_timestep
    # the double integrator exactly: a_t moves v_t+1 = v_t + a_t dt, and x by v dt + a dt^2 / 2
    velocity0 = np.stack([np.full(count, 4.9), np.zeros(count)], axis=1)
    actions = random.uniform(-0.05, 0.05, size=(count, steps, 2))
    velocities = velocity0[:, None] + np.cumsum(actions, axis=1) * dt - actions * dt
    positions = np.cumsum(velocities * dt + actions * dt**2 / 2, axis=1) - 4.5
    states = np.zeros((count, steps, 4))
    states[..., [0, 2]], states[..., [1, 3]] = positions, velocities
    found = coverage(_dataset(robot, states, actions), robot)
    assert found.displacement_median == pytest.approx(found.reach, rel=0.03)
    assert min(found.explained) > 0.99
    assert found.warnings == []
