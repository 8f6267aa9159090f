"""Model mismatch (envs/perturb.py): a perturbed robot moves as its perturbed physics says, the
oracle's rollouts stay on the nominal model, and a nominal perturbation changes nothing, bit for bit."""

import gymnasium
import numpy as np
import pytest

import envs
from envs import scene
from envs.perturb import Perturbation
from envs.rollout import Rollouts
from safediff.planning import OracleSettings, PlannerConfig
from safediff.planning.mppi import OracleMPC

# A constant action from rest, and the state entries whose rate it sets: the point mass's
# velocities (force / mass) and the quadrotor's pitch rate (torque (T1 - T2) d / inertia; gravity
# pulls on its height, which no factor here scales).
PUSHES = {"point_mass": ([3.0, -2.0], [1, 3]), "quadrotor2d": ([0.55, 0.45], [6])}


def _model_arrays(model) -> dict[str, np.ndarray]:
    return {
        name: np.array(getattr(model, name))
        for name in dir(model)
        if not name.startswith("_") and isinstance(getattr(model, name, None), np.ndarray)
    }


def _after_one_step(robot: str, scenario: str = "empty", resets: int = 1, **options) -> np.ndarray:
    """The state after one control step of the robot's push from the reset state (seed 0)."""
    action = np.array(PUSHES[robot][0])
    env = envs.load(robot, scenario, task_kwargs={"random": 0, **options})
    for _ in range(resets):
        env.reset()
    assert np.array_equal(env.physics.robot_state()[PUSHES[robot][1]], np.zeros(len(PUSHES[robot][1])))  # at rest
    return env.step(action).observation["state"]


@pytest.mark.parametrize("factor", ["mass", "gain"])
@pytest.mark.parametrize("robot", sorted(PUSHES))
def test_a_heavier_or_weaker_robot_accelerates_less_by_the_factor(robot, factor):
    """Mass 2 (the quadrotor's pitch: its inertia, scaled with the mass) or gain 0.5: half the rate
    after one step. RK4 integrates a constant acceleration exactly, so the rates are the
    accelerations times 0.1 s up to rounding: the tolerance is rounding's. Reset twice: a
    perturbation applied again does not compound."""
    value = {"mass": 2.0, "gain": 0.5}[factor]
    rates = PUSHES[robot][1]
    nominal = _after_one_step(robot)[rates]
    perturbed = _after_one_step(robot, resets=2, perturb={factor: value})[rates]
    assert np.all(np.abs(nominal) > 0.1)
    np.testing.assert_allclose(perturbed / nominal, 0.5, rtol=1e-12)


def test_mass_scales_the_robots_bodies_only_and_from_the_nominal_values():
    env = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 0, "perturb": {"mass": 3.0}})
    model = env.physics.model.ptr
    before = _model_arrays(model)
    robot = scene.robot_bodies(model, "robot")
    for _ in range(2):
        env.reset()
        np.testing.assert_array_equal(model.body_mass[robot], 3.0 * before["body_mass"][robot])
        np.testing.assert_array_equal(model.body_inertia[robot], 3.0 * before["body_inertia"][robot])
        np.testing.assert_array_equal(model.body_mass[~robot], before["body_mass"][~robot])


def test_damping_slows_a_damped_robot_as_its_equation_says_and_leaves_undamped_ones_alone():
    """The example unicycle (1 kg, 2 N s/m on its slides) pushed forward by 5 N from rest reaches
    v = F / c (1 - exp(-c t / m)) after t = 0.1 s, with c its damping times the factor; RK4's
    error at 0.01 s substeps is about 2e-8 of that. The point mass has no damping to scale."""
    for factor in (1.0, 2.0):
        env = envs.load("unicycle", "empty", task_kwargs={"random": 0, "perturb": {"damping": factor}})
        env.reset()
        speed = env.step(np.array([5.0, 0.0])).observation["state"][1]
        c = 2.0 * factor
        assert speed == pytest.approx(5.0 / c * (1 - np.exp(-c * 0.1)), rel=1e-6)
    undamped = _after_one_step("point_mass", perturb={"damping": 3.0})
    np.testing.assert_array_equal(undamped, _after_one_step("point_mass"))


@pytest.mark.parametrize("delay", [1, 2])
@pytest.mark.parametrize("robot", sorted(PUSHES))
def test_a_delay_applies_the_action_commanded_that_many_steps_before(robot, delay):
    """Zeros first (projected onto the action set: the quadrotor's least thrust), then each
    command `delay` steps late: the episode of the commands shifted, bit for bit."""
    spec = envs.ROBOTS[robot]
    commands = spec.actions.sample(np.random.RandomState(1), 8)
    shifted = np.concatenate([np.zeros((delay, spec.action_dim)), commands[:-delay]])
    late = envs.load(robot, "static", task_kwargs={"random": 3, "perturb": {"delay": delay}})
    plain = envs.load(robot, "static", task_kwargs={"random": 3})
    late.reset(), plain.reset()
    for command, applied in zip(commands, shifted):
        states = [env.step(a).observation["state"] for env, a in ((late, command), (plain, applied))]
        np.testing.assert_array_equal(states[0], states[1])
        np.testing.assert_array_equal(late.task.applied_action, spec.actions.project(applied))


def _noisy_episode(seed: int, noise: float, steps: int = 40) -> tuple[np.ndarray, np.ndarray, list, list]:
    """Observed and true states, flat observations without the state, and rewards of a point mass at rest."""
    env = gymnasium.make(envs.gym_id(envs.ROBOTS["point_mass"], "static"), perturb={"noise": noise})
    flat, _ = env.reset(seed=seed)
    physics, task = env.unwrapped.dm_env.physics, env.unwrapped.dm_env.task
    observed, true, rest, rewards = [flat[:4]], [physics.robot_state()], [flat[4:]], []
    for _ in range(steps):
        flat, reward, _, _, _ = env.step(np.zeros(2))
        np.testing.assert_array_equal(task.observed_state, flat[:4])
        observed.append(flat[:4]), true.append(physics.robot_state()), rest.append(flat[4:]), rewards.append(reward)
    return np.array(observed), np.array(true), rest, rewards


def test_noise_changes_the_observed_state_only_and_repeats_with_the_seed():
    observed, true, rest, rewards = _noisy_episode(5, 0.05)
    clean_observed, clean_true, clean_rest, clean_rewards = _noisy_episode(5, 0.0)
    np.testing.assert_array_equal(clean_observed, clean_true)
    np.testing.assert_array_equal(true, clean_true)  # the physics, reward, goal and obstacles: untouched
    assert rewards == clean_rewards
    np.testing.assert_array_equal(rest, clean_rest)
    error = observed - true
    assert abs(error.std() / 0.05 - 1) < 0.2  # 164 draws: the estimate's spread is about 6 %
    np.testing.assert_array_equal(_noisy_episode(5, 0.05)[0], observed)
    other_observed, other_true, _, _ = _noisy_episode(6, 0.05)
    assert not np.allclose(other_observed - other_true, error)


NOMINAL = [Perturbation(), {}, {"mass": 1.0, "delay": 0, "noise": 0.0}, {"gain": 1, "damping": 1.0}]


@pytest.mark.parametrize("perturb", NOMINAL, ids=["Perturbation()", "{}", "mass-delay-noise", "gain-damping"])
def test_a_nominal_perturbation_changes_nothing_bit_for_bit(perturb):
    """Two episodes in a row (the task's random stream carries over) in the dynamic scenario, and the model."""
    spec = envs.ROBOTS["quadrotor2d"]
    runs = []
    for options in ({}, {"perturb": perturb}):
        env = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 4, **options})
        actions, record = np.random.RandomState(0), []
        for _ in range(2):
            time_step = env.reset()
            record.append(np.concatenate(list(time_step.observation.values()), axis=None))
            while not time_step.last():
                time_step = env.step(spec.actions.sample(actions))
                record.append(np.concatenate([*time_step.observation.values(), [time_step.reward]], axis=None))
            record.append(str(env.task.outcome))
        runs.append((record, _model_arrays(env.physics.model.ptr)))
    (plain, plain_model), (nominal, nominal_model) = runs
    assert len(plain) == len(nominal)
    for a, b in zip(plain, nominal):
        np.testing.assert_array_equal(a, b)
    for name, values in plain_model.items():
        np.testing.assert_array_equal(nominal_model[name], values, err_msg=name)


@pytest.mark.parametrize("obstacles", ["ignored", "tracked"])
def test_the_oracles_rollouts_run_on_the_nominal_model(obstacles):
    """The rollouts of a perturbed episode are those of the unperturbed one, bit for bit, while
    the perturbed episode itself goes elsewhere; the nominal model is the unperturbed one."""
    spec = envs.ROBOTS["quadrotor2d"]
    perturb = {"mass": 2.0, "gain": 0.7, "damping": 2.0}
    actions = spec.actions.sample(np.random.RandomState(0), (4, 6))
    paths, models, stepped = [], [], []
    for options in ({}, {"perturb": perturb}):
        env = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 2, **options})
        env.reset()
        paths.append(Rollouts(env.physics, obstacles=obstacles).run(env.physics.snapshot(), actions))
        models.append(_model_arrays(env.physics.nominal_model()))
        stepped.append([env.step(a).observation["state"] for a in actions[0]])
    np.testing.assert_array_equal(paths[0].states, paths[1].states)
    np.testing.assert_array_equal(paths[0].positions, paths[1].positions)
    np.testing.assert_array_equal(paths[0].states[0, 1:], stepped[0])  # the nominal episode's own future
    assert not np.allclose(stepped[0], stepped[1])
    for name, values in models[0].items():
        np.testing.assert_array_equal(models[1][name], values, err_msg=name)


def test_the_oracle_plans_from_the_true_state_under_observation_noise():
    """Its observation is noisy, the physics it plans through is not: it acts, and the bound
    environment's check compares the observation with what the task observed."""
    env = envs.load("point_mass", "static", task_kwargs={"random": 0, "perturb": {"noise": 0.1}})
    observation = env.reset().observation
    assert not np.allclose(observation["state"], env.physics.robot_state(), atol=1e-3)
    config = PlannerConfig(method="oracle", oracle=OracleSettings(oracle_samples=4, oracle_horizon=0.3))
    planner = OracleMPC(envs.ROBOTS["point_mass"], config, [0])
    planner.bind([env])
    assert planner.act([observation]).shape == (1, 2)


def test_the_command_line_form_and_the_record():
    perturbation = Perturbation.parse(["mass=2.0", "delay=1", "noise=0.01"])
    assert (
        perturbation
        == Perturbation(mass=2.0, delay=1, noise=0.01)
        == Perturbation.from_mapping(perturbation.describe())
    )
    assert perturbation.describe() == {"mass": 2.0, "delay": 1, "noise": 0.01} and not perturbation.nominal
    assert Perturbation.parse([]).describe() == {} and Perturbation.of(None).nominal
    assert Perturbation.parse("gain=0.5") == Perturbation(gain=0.5)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Perturbation.parse(["mass"]), r"perturbation 'mass' is not NAME=VALUE with a number, e.g. mass=2.0"),
        (lambda: Perturbation.parse(["mass=heavy"]), r"'mass=heavy' is not NAME=VALUE"),
        (lambda: Perturbation.parse(["mass=2", "mass=3"]), r"'mass' is given twice"),
        (lambda: Perturbation.parse(["speed=2"]), r"unknown perturbation 'speed'; known: mass, gain, damping, delay"),
        (lambda: Perturbation(mass=0.0), r"mass is a factor on the nominal value: positive and finite, got 0.0"),
        (lambda: Perturbation(gain=float("inf")), r"gain is a factor .* got inf"),
        (lambda: Perturbation(damping=-1.0), r"damping is a factor"),
        (lambda: Perturbation(delay=1.5), r"delay is a whole number of control steps >= 0, got 1.5"),
        (lambda: Perturbation(delay=-1), r"delay is a whole number"),
        (lambda: Perturbation(noise=-0.1), r"noise is a standard deviation .* >= 0, got -0.1"),
        (lambda: Perturbation(mass="2"), r"perturbation mass must be a number, got '2'"),
        (
            lambda: envs.load("point_mass", "empty", task_kwargs={"perturb": "mass=2"}),
            r"perturb must be a Perturbation",
        ),
        (
            lambda: gymnasium.make(envs.gym_id(envs.ROBOTS["point_mass"], "empty"), perturb={"mas": 2.0}),
            r"unknown perturbation 'mas'",
        ),
    ],
)
def test_bad_perturbations_are_refused_with_what_is_wrong(make, message):
    with pytest.raises((ValueError, TypeError), match=message):
        make()
