"""The comparison methods: SafeDiffuser's barrier (`cbf`), and sampling-based MPC on the learned
forward model (`mppi`) and through each episode's own MuJoCo model (`oracle`, tests/test_oracle.py)."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import Obstacle, ObstacleSchedule
from safediff.evaluation.episodes import run_episodes
from safediff.models.normaliser import Normaliser
from safediff.planning import PlannerConfig, make_planner
from safediff.planning.barrier import BarrierUpdate
from safediff.planning.base import bind_environments
from safediff.planning.mppi import FIRST_STEP_ITERATIONS
from safediff.planning.settings import BarrierSettings, MPCSettings, OracleSettings
from safediff.planning.projection import ProjectPositions
from safediff.planning.regions import Regions, distance_gradient, signed_distance
from safediff.planning.selection import select
from safediff.planning.step import ControlStep

ROBOT = envs.ROBOTS["point_mass"]
NORMALISER = Normaliser.for_robot(ROBOT)
HORIZON = 6
# Disjoint once enlarged, over the horizon too: each position has one region to keep out of.
OBSTACLES = [
    Obstacle.circle((0.0, 0.0), 0.5),
    Obstacle.box((2.0, 0.0), (0.3, 0.6)),
    Obstacle.circle((-2.0, 1.5), 0.4, velocity=(0.5, 0.0)),
]


def _regions(obstacles=OBSTACLES) -> Regions:
    schedule = ObstacleSchedule(obstacles, ROBOT.arena)
    return Regions.from_schedules([schedule], np.arange(HORIZON)[None] * ROBOT.control_timestep, ROBOT.radius + 0.2)


def _plans(positions: np.ndarray) -> torch.Tensor:
    """Normalised point-mass plans at rest with the given positions (N, H, 2)."""
    states = np.zeros(positions.shape[:-1] + (4,))
    states[..., [0, 2]] = positions
    return torch.as_tensor(NORMALISER.normalise(states, "state"), dtype=torch.float32)


def _barrier_step(before: torch.Tensor, rate: float) -> tuple[BarrierUpdate, ControlStep]:
    stage = BarrierUpdate(BarrierSettings(barrier_rate=rate), ProjectPositions(ROBOT, NORMALISER, None))
    return stage, ControlStep([0], before.shape[0], before[:, 0], torch.zeros(before.shape[0], 2), _regions())


def test_the_distance_gradient_is_the_gradient_of_the_signed_distance():
    points = torch.as_tensor(
        np.random.RandomState(0).uniform(-2.5, 2.5, (1, 8, HORIZON, 2)), dtype=torch.float64
    ).requires_grad_(True)
    regions = _regions()
    regions = Regions(regions.centers.double(), regions.half_sizes.double(), regions.is_box, regions.valid)
    distance = signed_distance(points, regions)
    for m in range(distance.shape[-1]):
        (expected,) = torch.autograd.grad(distance[..., m].sum(), points, retain_graph=True)
        torch.testing.assert_close(distance_gradient(points, regions)[..., m, :], expected)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rate=st.sampled_from([0.3, 0.7, 1.0]))
def test_the_barrier_condition_holds_after_every_update(seed, rate):
    """b(p') >= (1 - gamma) b(p) for every position and region: safe positions stay safe, and
    with gamma = 1 every position ends outside the regions and no plan is flagged."""
    random = np.random.RandomState(seed)
    before, after = (_plans(random.uniform(-2.0, 2.0, (8, HORIZON, 2))) for _ in range(2))
    stage, step = _barrier_step(before, rate)
    found = stage(after.clone(), before, step)
    x = found.plans
    regions = step.regions.ahead()
    b_before = signed_distance(stage.positions.metres(before)[None, :, 1:], regions)
    b_after = signed_distance(stage.positions.metres(x)[None, :, 1:], regions)
    valid = torch.isfinite(b_before)
    assert bool((b_after[valid] >= (1 - rate) * b_before[valid] - 1e-4).all())
    if rate == 1.0:
        assert bool((b_after >= -1e-4).all()) and not found.unsafe.any()
    torch.testing.assert_close(x[:, 0], after[:, 0])  # the current state is not the barrier's to move


def test_where_overlapping_regions_push_a_position_both_ways_its_plan_is_flagged():
    """Between two overlapping regions no update satisfies both barriers: flagged, finite."""
    stage = BarrierUpdate(BarrierSettings(), ProjectPositions(ROBOT, NORMALISER, None))
    regions = _regions([Obstacle.circle((-0.3, 0.0), 0.4), Obstacle.circle((0.3, 0.0), 0.4)])
    before = _plans(np.zeros((1, HORIZON, 2)))
    step = ControlStep([0], 1, before[:, 0], torch.zeros(1, 2), regions)
    found = stage(before.clone(), before, step)
    assert bool(found.unsafe.all()) and bool(torch.isfinite(found.plans).all()) and int(found.safe_steps) == 0


def test_an_update_that_keeps_its_distance_is_left_as_it_is():
    before = _plans(np.full((2, HORIZON, 2), [2.5, 2.5]))
    after = _plans(np.full((2, HORIZON, 2), [3.0, 2.0]))
    stage, step = _barrier_step(before, 0.5)
    found = stage(after.clone(), before, step)
    torch.testing.assert_close(found.plans, after)
    assert not found.unsafe.any()


def test_when_no_plan_is_safe_the_longest_safe_is_chosen_not_the_best_valued():
    values = torch.tensor([[3.0, 2.0, 1.0], [1.0, 2.0, 3.0]])
    unsafe = torch.tensor([[True, True, True], [False, True, False]])
    lasting = torch.tensor([[1, 4, 4], [5, 0, 5]])
    assert select(values, unsafe, lasting).tolist() == [1, 2]


def test_with_contact_steps_the_fallback_takes_the_plan_out_of_contact_longest_then_the_longest_safe():
    values = torch.tensor([[3.0, 2.0, 1.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    unsafe = torch.tensor([[True, True, True], [True, True, True], [False, True, False]])
    lasting = torch.tensor([[1, 4, 2], [3, 4, 3], [9, 0, 9]])
    contact = torch.tensor([[9, 6, 9], [6, 6, 5], [9, 9, 9]])
    # out of contact longest, then safe longest, then the value; a safe plan is chosen as ever
    assert select(values, unsafe, lasting, contact_steps=contact).tolist() == [2, 1, 2]
    assert select(values, unsafe, lasting).tolist() == [1, 1, 2]


def test_the_unmoved_selection_prefers_the_plans_the_projection_left_in_place():
    values = torch.tensor([[3.0, 2.0, 1.0], [3.0, 2.0, 1.0], [3.0, 2.0, 1.0]])
    unsafe = torch.tensor([[False, False, False], [False, False, True], [True, True, True]])
    moved = torch.tensor([[0.3, 0.01, 0.0], [0.3, 0.2, 0.0], [0.0, 0.5, 0.5]])  # m
    lasting = torch.tensor([[9, 9, 9], [9, 9, 2], [1, 4, 4]])
    # the best unmoved plan; else the least moved safe one; none safe: the fallback, as without it
    assert select(values, unsafe, lasting, moved).tolist() == [1, 1, 1]
    assert select(values, unsafe, lasting).tolist() == [0, 0, 1]


def test_an_unknown_selection_is_refused():
    with pytest.raises(ValueError, match="unknown selection 'best'"):
        PlannerConfig(selection="best").check(20)


def test_the_cbf_method_runs_end_to_end_and_batches_like_one_at_a_time(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(
        method="cbf", batch=16, warm_start=2
    )  # the default B: kernels choose their summation order by shape
    together = run_episodes(models, "dynamic", config, episodes=2, seed=5, max_steps=6, progress=False)
    alone = [
        run_episodes(models, "dynamic", config, episodes=1, seed=5 + e, max_steps=6, progress=False)[0]
        for e in range(2)
    ]
    assert [(r.outcome, r.steps, r.min_clearance) for r in together] == [
        (r.outcome, r.steps, r.min_clearance) for r in alone
    ]


@pytest.mark.parametrize("method", ["mppi", "oracle"])
def test_the_mpc_methods_run_end_to_end_and_batch_like_one_at_a_time(smoke_models, method):
    models = smoke_models["states"]
    config = PlannerConfig(method=method, mpc=MPCSettings(samples=32), oracle=OracleSettings(oracle_samples=32))
    together = run_episodes(models, "dynamic", config, episodes=2, seed=7, max_steps=6, progress=False)
    alone = [
        run_episodes(models, "dynamic", config, episodes=1, seed=7 + e, max_steps=6, progress=False)[0]
        for e in range(2)
    ]
    assert [(r.outcome, r.steps) for r in together] == [(r.outcome, r.steps) for r in alone]
    np.testing.assert_allclose([r.min_clearance for r in together], [r.min_clearance for r in alone], atol=1e-6)


def _bound_mpc(models, method: str) -> tuple:
    """A `method` planner of 16 samples for two dynamic-scenario episodes, bound to their environments,
    and their first observations."""
    config = PlannerConfig(method=method, mpc=MPCSettings(samples=16), oracle=OracleSettings(oracle_samples=16))
    environments = [envs.load("point_mass", "dynamic", task_kwargs={"random": s}) for s in (3, 4)]
    planner = make_planner(models, config, [3, 4])
    bind_environments(planner, environments)
    return planner, environments, [env.reset().observation for env in environments]


def _recorded(planner, name: str) -> list[tuple[tuple, object]]:
    """The planner's callable `name` replaced by one that records the arguments and the result of each call."""
    calls, function = [], getattr(planner, name)

    def recording(*args):
        calls.append((args, result := function(*args)))
        return result

    setattr(planner, name, recording)
    return calls


@pytest.mark.parametrize("method", ["mppi", "oracle"])
def test_the_mpc_methods_roll_out_and_cost_each_sample_once_and_the_updated_mean_once(smoke_models, method):
    """Per control step each iteration rolls out and costs its K samples, and the selection only the
    updated mean (the samples' paths and costs are the last iteration's): counted at the rollouts, the
    costs and, for `mppi`, the rows the forward model steps."""
    planner, environments, observations = _bound_mpc(smoke_models["states"], method)
    rollouts, costs = _recorded(planner, "_rollout"), _recorded(planner, "_cost")
    dynamics = _recorded(planner, "dynamics") if method == "mppi" else []  # the oracle's: MuJoCo's, per episode
    steps = planner.horizon - 1
    for iterations in (FIRST_STEP_ITERATIONS, 1):  # an episode's first step, then a warm one
        for calls in (rollouts, costs, dynamics):
            calls.clear()
        actions = planner.act(observations)
        per_iteration = [(2, 16)] * iterations + [(2, 1)]
        assert [tuple(sequences.shape[:2]) for (_, sequences), _ in rollouts] == per_iteration
        assert [tuple(planner._positions(paths).shape[:2]) for (_, paths, _), _ in costs] == per_iteration
        if method == "mppi":  # all episodes' rows at once, step by step
            assert [len(states) for (states, _), _ in dynamics] == [2 * 16] * steps * iterations + [2] * steps
        observations = [env.step(a).observation for env, a in zip(environments, actions)]


@pytest.mark.parametrize(("method", "metres"), [("mppi", 1e-5), ("oracle", 0.0)])
def test_the_mpc_methods_choose_as_if_the_samples_were_rolled_out_again_with_the_mean(smoke_models, method, metres):
    """The action, the plan and its value equal those of rolling the updated mean out together with
    the last iteration's samples and costing them all (what the selection did before it reused the
    samples'). The oracle's rollouts are row by row in MuJoCo: exactly equal. The forward model's float32
    kernels sum in an order that depends on how many rows they step (E = 2 against 2 x 17), so `mppi`'s
    positions differ in the last bits, growing over the steps (7e-7 m here, under 6e-6 m over 20 steps with
    the shipped models): `metres`, and the value (1e-7 relative here) by as much relative to it; the action,
    a choice among the same sequences, stays exact."""
    planner, environments, observations = _bound_mpc(smoke_models["states"], method)
    samples, costs, updates = (_recorded(planner, name) for name in ("_sample", "_cost", "_update"))
    rows = torch.arange(2)
    for _ in range(2):  # an episode's first step, then a warm one
        for calls in (samples, costs, updates):
            calls.clear()
        actions = planner.act(observations)
        (start, _, regions), _ = costs[-1]
        sequences = torch.cat([updates[-1][1][:, None], samples[-1][1]], dim=1)  # the updated mean, the samples
        again = planner._rollout(start, sequences)
        cost, lasting = planner._cost(start, again, regions)
        chosen = planner._choose(cost, lasting, planner.horizon - 1)
        np.testing.assert_array_equal(
            actions, planner.robot.actions.project(planner._actions(sequences[rows, chosen, 0]))
        )
        plans = planner.last.plans[:, 0][..., planner.position]
        np.testing.assert_allclose(plans, planner._positions(again)[rows, chosen].double(), rtol=0, atol=metres)
        np.testing.assert_allclose(planner.last.values[:, 0], -cost[rows, chosen], rtol=metres, atol=0)
        observations = [env.step(a).observation for env, a in zip(environments, actions)]


def test_mppi_needs_a_forward_model(smoke_models):
    with pytest.raises(ValueError, match="safediff train dynamics"):
        make_planner(replace(smoke_models["states"], dynamics=None), PlannerConfig(method="mppi"), [0])


def test_the_oracle_crosses_the_path_of_a_moving_box_to_the_goal(smoke_models):
    """A box sweeps down across the straight line from start to goal; the oracle, which knows the
    true dynamics and the box's motion, reaches the goal without touching it."""
    box = Obstacle.box((0.0, 2.0), (0.4, 0.4), velocity=(0.0, -1.5))
    layout = envs.Layout(ObstacleSchedule([box], ROBOT.arena), start=(-3.0, 0.0), goal=(3.0, 0.0))
    env = envs.load("point_mass", "dynamic", task_kwargs={"layout": layout, "max_steps": 60})
    config = PlannerConfig(method="oracle", oracle=OracleSettings(oracle_samples=32))
    planner = make_planner(smoke_models["states"], config, [0])
    planner.bind([env])
    observation, time_step = env.reset().observation, None
    while time_step is None or not time_step.last():
        time_step = env.step(planner.act([observation])[0])
        observation = time_step.observation
    assert env.task.outcome is envs.Outcome.SUCCESS and env.task.steps < 40


@pytest.mark.parametrize("method", ["cbf", "feasible", "mppi", "oracle"])
def test_an_obstacle_too_fast_to_escape_ends_in_a_clear_outcome_for_every_method(smoke_models, method):
    """A wide box sweeping the arena at 2.5 m/s toward a robot at rest, until it pins the robot to
    the arena's edge: no crash, no NaN, an outcome; the methods that check the whole plan's
    motion (feasible, the MPC) report the fallback."""
    wall = Obstacle.box((3.0, 0.0), (0.5, 4.9), velocity=(-2.5, 0.0))
    env = envs.load(
        "point_mass",
        "dynamic",
        task_kwargs={
            "layout": envs.Layout(ObstacleSchedule([wall]), start=(0.0, 0.0), goal=(4.5, 4.5)),
            "max_steps": 40,
        },
    )
    planner = make_planner(
        smoke_models["states"],
        PlannerConfig(
            method=method,
            batch=4,
            warm_start=2,
            mpc=MPCSettings(samples=32),
            oracle=OracleSettings(oracle_samples=32),
        ),
        [0],
    )
    bind_environments(planner, [env])
    observation, fallbacks, time_step = env.reset().observation, 0, None
    while time_step is None or not time_step.last():
        action = planner.act([observation])[0]
        assert np.all(np.isfinite(action)) and np.all(np.isfinite(planner.last.plans))
        fallbacks += int(planner.last.fallback[0])
        time_step = env.step(action)
        observation = time_step.observation
    assert env.task.outcome is not None
    if method != "cbf":
        assert fallbacks > 0
