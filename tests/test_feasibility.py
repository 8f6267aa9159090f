"""The `feasible` method: plans the robot can follow, safe at and between their steps.

The stage is checked with the point mass's exact double integrator as its forward and inverse
models (a test instrument: the planner itself only ever uses learned models), so that every
property holds to rounding: plans start at the current state, their actions lie in the action
set, they follow the forward model, and unflagged ones keep every step and segment outside
the enlarged regions. End to end, the method runs on the smoke models.
"""

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import Obstacle, ObstacleSchedule
from safediff.evaluation.episodes import evaluate, run_episodes
from safediff.models.normaliser import Normaliser
from safediff.planning import Planner, PlannerConfig
from safediff.planning.feasibility import MakeFeasible, RescaledActions, Rollout
from safediff.planning.settings import FeasibleSettings
from safediff.planning.projection import ActionSetProjection, ProjectPositions
from safediff.planning.regions import Regions, segment_distance, signed_distance
from safediff.planning.step import ControlStep

ROBOT = envs.ROBOTS["point_mass"]
NORMALISER = Normaliser.for_robot(ROBOT)
DT = ROBOT.control_timestep
CONFIG = PlannerConfig(method="feasible", feasible=FeasibleSettings(feasible_passes=3))
HORIZON = 12


class ExactDynamics(torch.nn.Module):
    """The double integrator (x, vx, y, vy) under (ax, ay), in normalised units."""

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        s = NORMALISER.unnormalise(state.double(), "state")
        a = NORMALISER.unnormalise(action.double(), "action")
        position, velocity = s[..., [0, 2]], s[..., [1, 3]]
        after = torch.stack([position + velocity * DT + 0.5 * a * DT**2, velocity + a * DT], dim=-1).reshape(
            s.shape
        )  # (x, vx, y, vy)
        return NORMALISER.normalise(after, "state").float()


class ExactInverse(torch.nn.Module):
    def forward(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        s, n = (NORMALISER.unnormalise(v.double(), "state") for v in (state, next_state))
        return NORMALISER.normalise((n[..., [1, 3]] - s[..., [1, 3]]) / DT, "action").float()


def _stage(settings: FeasibleSettings = CONFIG.feasible) -> MakeFeasible:
    action_set = ActionSetProjection(ROBOT, NORMALISER)
    positions = ProjectPositions(ROBOT, NORMALISER, None)
    return MakeFeasible(ROBOT, settings, Rollout(ExactDynamics()), ExactInverse(), action_set, positions)


def _step(start: np.ndarray, batch: int, obstacles: list[Obstacle]) -> ControlStep:
    schedule = ObstacleSchedule(obstacles, ROBOT.arena)
    regions = (
        Regions.from_schedules([schedule], np.arange(HORIZON)[None] * DT, ROBOT.radius + CONFIG.margin)
        if obstacles
        else None
    )
    states = torch.as_tensor(NORMALISER.normalise(start, "state"), dtype=torch.float32)[None].repeat(batch, 1)
    return ControlStep([0], batch, states, torch.zeros(batch, 2), regions)


def _physical(x: torch.Tensor) -> np.ndarray:
    return NORMALISER.unnormalise(x.double(), "state").numpy()


def _accelerations(states: np.ndarray) -> np.ndarray:
    """What the robot would have to command between consecutive plan states, from the velocities."""
    return np.diff(states[..., [1, 3]], axis=-2) / DT


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    speed=st.floats(0.0, 4.0),
    obstacle_x=st.floats(0.6, 2.5),
    radius=st.floats(0.1, 0.5),
)
def test_unflagged_plans_start_here_follow_the_model_stay_in_the_action_set_and_clear_every_segment(
    seed, speed, obstacle_x, radius
):
    generator = torch.Generator().manual_seed(seed)
    start = np.array([0.0, speed, 0.0, 0.0])
    obstacles = [
        Obstacle.circle((obstacle_x, 0.05), radius),
        Obstacle.box((-2.0, 1.5), (0.3, 0.2), velocity=(1.0, -0.5)),
    ]
    step = _step(start, 8, obstacles)
    x = step.fix_first_state(torch.rand(8, HORIZON, ROBOT.state_dim, generator=generator) * 1.2 - 0.6)
    stage = _stage()
    found = stage(x, x, step)
    x = found.plans
    states = _physical(x)
    np.testing.assert_allclose(states[:, 0], np.broadcast_to(start, (8, 4)), atol=1e-5)
    assert np.all(np.abs(_accelerations(states)) <= 5.0 + 1e-3)
    rollout = stage.rollout(x[:, 0], stage.actions(x))
    torch.testing.assert_close(rollout, x, atol=2e-5, rtol=0)
    safe = ~found.unsafe[0]
    metres = torch.as_tensor(states[safe][..., [0, 2]][None])
    if safe.any():
        assert (signed_distance(metres[:, :, 1:], step.regions.ahead()) >= 0).all()
        assert (segment_distance(metres, step.regions) >= 0).all()


def test_a_safe_feasible_plan_is_left_as_it_is():
    stage, step = _stage(), _step(np.array([0.0, 1.0, 0.0, 0.5]), 4, [Obstacle.circle((3.0, -3.0), 0.3)])
    actions = torch.rand(4, HORIZON - 1, 2, generator=torch.Generator().manual_seed(0)) * 0.6 - 0.3
    plan = stage.rollout(step.states, actions)
    found = stage(plan.clone(), plan, step)
    torch.testing.assert_close(found.plans, plan, atol=1e-5, rtol=0)
    assert not found.unsafe.any()


def test_where_projection_asks_the_impossible_the_feasible_plan_is_reachable_and_says_it_hits():
    """A robot at 3.3 m/s with an obstacle 0.6 m ahead: the projected plan swerves harder than
    5 m/s^2 allows and is reported safe; no reachable plan misses it (braking takes 1.1 m, and
    0.27 s of full sideways thrust moves 0.18 m of the 0.55 needed), and the feasible stage says so."""
    start = np.array([0.0, 3.3, 0.0, 0.0])
    step = _step(start, 1, [Obstacle.circle((0.9, 0.02), 0.3)])
    straight = np.stack([start + t * np.array([3.3 * DT, 0.0, 0.0, 0.0]) for t in range(HORIZON)])
    x = torch.as_tensor(NORMALISER.normalise(straight, "state"), dtype=torch.float32)[None]
    projection = ProjectPositions(ROBOT, NORMALISER, None)(x, x, step)
    assert np.abs(_accelerations(_physical(projection.plans))).max() > 10.0 and not projection.unsafe.any()
    feasible = _stage()(x, x, step)
    assert np.abs(_accelerations(_physical(feasible.plans))).max() <= 5.0 + 1e-3
    assert feasible.unsafe.all() and int(feasible.safe_steps) < 5


def test_the_feasible_method_runs_end_to_end_and_batches_like_one_at_a_time(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(method="feasible", batch=16, warm_start=2)
    together = run_episodes(models, "dynamic", config, episodes=2, seed=3, max_steps=8, progress=False)
    alone = [
        run_episodes(models, "dynamic", config, episodes=1, seed=3 + e, max_steps=8, progress=False)[0]
        for e in range(2)
    ]
    assert [(r.outcome, r.steps, r.min_clearance) for r in together] == [
        (r.outcome, r.steps, r.min_clearance) for r in alone
    ]
    summary = evaluate(
        smoke_models["states-actions"],
        "static",
        PlannerConfig(method="feasible", batch=2, warm_start=2),
        episodes=1,
        max_steps=5,
        progress=False,
    )
    assert summary["settings"]["method"] == "feasible"


def test_the_feasible_method_needs_a_forward_model(smoke_models):
    models = replace(smoke_models["states"], dynamics=None)
    with pytest.raises(ValueError, match="safediff train dynamics"):
        Planner(models, PlannerConfig(method="feasible"))


def test_when_every_plan_is_hit_an_evasive_manoeuvre_takes_the_worst_ones_place():
    """A box closes in at 2.5 m/s on a robot at rest whose plans all stay put: each is flagged,
    and a sideways manoeuvre (5 m/s^2 for 0.5 s) clears the box, so it replaces one of them."""
    start = np.array([0.0, 0.0, 0.0, 0.0])
    step = _step(start, 4, [Obstacle.box((1.5, 0.0), (0.2, 0.2), velocity=(-2.5, 0.0))])
    still = torch.as_tensor(NORMALISER.normalise(np.tile(start, (4, HORIZON, 1)), "state"), dtype=torch.float32)
    stage = _stage()
    unchanged = stage.rollout(still[:, 0], stage.actions(still))
    assert stage._safe_steps(unchanged, step.regions, step.count).max() < HORIZON - 1
    found = stage(still.clone(), still, step)
    assert int(found.safe_steps.max()) == HORIZON - 1 and int((~found.unsafe).sum()) == 1
    escaped = int(torch.nonzero(~found.unsafe[0])[0])
    states = _physical(found.plans[escaped])
    assert abs(states[-1, 2]) > 0.45 and np.all(np.abs(_accelerations(states)) <= 5.0 + 1e-3)
    torch.testing.assert_close(
        found.first_actions[escaped], stage.actions(found.plans[escaped : escaped + 1])[0, 0], atol=1e-6, rtol=0
    )


def _escaping_stage(samples: int) -> MakeFeasible:
    return _stage(replace(CONFIG.feasible, escape_samples=samples))


def test_the_escape_samples_are_the_sixteen_manoeuvres_then_held_random_actions_of_the_action_set():
    sixteen, escaping = _stage().escapes(HORIZON), _escaping_stage(64).escapes(HORIZON)
    assert escaping.shape == (16 + 64, HORIZON - 1, ROBOT.action_dim)
    torch.testing.assert_close(escaping[:16], sixteen, atol=0, rtol=0)
    torch.testing.assert_close(escaping, _escaping_stage(64).escapes(HORIZON), atol=0, rtol=0)  # drawn once, seeded
    physical = NORMALISER.unnormalise(escaping[16:].double(), "action").numpy()
    assert ROBOT.actions.contains(physical.reshape(-1, ROBOT.action_dim), tolerance=1e-5).all()
    hold = CONFIG.feasible.evade_steps
    pieces = physical[:, : (HORIZON - 1) // hold * hold].reshape(64, -1, hold, ROBOT.action_dim)
    np.testing.assert_allclose(pieces, np.broadcast_to(pieces[:, :, :1], pieces.shape), rtol=0, atol=0)
    assert np.unique(physical[:, 0].round(6), axis=0).shape[0] == 64


@pytest.mark.parametrize("goal_y", [-3.0, 3.0])
def test_of_the_escapes_that_last_the_escape_samples_take_the_one_that_ends_nearest_the_goal(goal_y):
    """The box of the test above closes in: escapes up and down both clear it for the whole horizon. The
    sixteen alone take the first that lasts; with escape samples, the one that ends nearest the goal."""
    start = np.array([0.0, 0.0, 0.0, 0.0])
    step = _step(start, 4, [Obstacle.box((1.5, 0.0), (0.2, 0.2), velocity=(-2.5, 0.0))])
    step = replace(step, targets=torch.tensor([[0.0, goal_y]]))
    still = torch.as_tensor(NORMALISER.normalise(np.tile(start, (4, HORIZON, 1)), "state"), dtype=torch.float32)
    found = _escaping_stage(64)(still.clone(), still, step)
    assert int(found.safe_steps.max()) == HORIZON - 1 and int((~found.unsafe).sum()) == 1
    ends = _physical(found.plans)[:, -1, [0, 2]]
    escaped = int(torch.nonzero(~found.unsafe[0])[0])
    assert np.sign(ends[escaped, 1]) == np.sign(goal_y)
    candidates = _escaping_stage(64)
    rolled = candidates.rollout(still[:1, 0].repeat(80, 1), candidates.escapes(HORIZON))
    lasting = candidates._safe_steps(rolled, step.regions, 1)[0]
    distances = np.linalg.norm(_physical(rolled)[:, -1, [0, 2]] - [0.0, goal_y], axis=1)
    nearest = distances[(lasting == lasting.max()).numpy()].min()
    assert np.linalg.norm(ends[escaped] - [0.0, goal_y]) == pytest.approx(nearest, abs=1e-6)


def test_with_the_contact_fallback_the_escape_stays_out_of_contact_longest_then_safe_longest():
    """A box closes in at 4 m/s: no plan nor escape stays safe. The stage says how long each plan
    stays out of contact (the box enlarged by the robot's radius alone), and the escape it takes is
    the one of all escapes that stays out of contact longest, then safe longest."""
    start = np.array([0.0, 0.0, 0.0, 0.0])
    step = _step(start, 4, [Obstacle.box((1.5, 0.0), (0.2, 0.6), velocity=(-4.0, 0.0))])
    still = torch.as_tensor(NORMALISER.normalise(np.tile(start, (4, HORIZON, 1)), "state"), dtype=torch.float32)
    stage = _stage(replace(CONFIG.feasible, contact_fallback=True))
    found = stage(still.clone(), still, step)
    touching = step.regions.enlarged(ROBOT.radius)
    assert found.unsafe.all() and found.contact_steps is not None
    torch.testing.assert_close(found.contact_steps, stage._safe_steps(found.plans, touching, 1), atol=0, rtol=0)
    escapes = stage.rollout(still[:1, 0].repeat(16, 1), stage.escapes(HORIZON))
    rank = stage._safe_steps(escapes, touching, 1) * HORIZON + stage._safe_steps(escapes, step.regions, 1)
    assert int((found.contact_steps * HORIZON + found.safe_steps).max()) == int(rank.max())
    assert _stage()(still.clone(), still, step).contact_steps is None  # off: the fallback by safe steps alone


def test_an_evasive_manoeuvre_is_the_same_for_an_episode_planned_with_others_that_need_none():
    """Two episodes together, the first with the box of the test above closing in, the second with a
    box far away: the first's plans are those it gets alone, the second's are left as they were."""
    start, far = np.array([0.0, 0.0, 0.0, 0.0]), [Obstacle.box((-3.5, 3.5), (0.2, 0.2))]
    closing = [Obstacle.box((1.5, 0.0), (0.2, 0.2), velocity=(-2.5, 0.0))]
    schedules = [ObstacleSchedule(o, ROBOT.arena) for o in (closing, far)]
    times = np.tile(np.arange(HORIZON) * DT, (2, 1))
    regions = Regions.from_schedules(schedules, times, ROBOT.radius + CONFIG.margin)
    states = torch.as_tensor(NORMALISER.normalise(start, "state"), dtype=torch.float32)[None].repeat(8, 1)
    together = ControlStep([0, 1], 4, states, torch.zeros(8, 2), regions)
    still = torch.as_tensor(NORMALISER.normalise(np.tile(start, (8, HORIZON, 1)), "state"), dtype=torch.float32)
    stage = _stage()
    both = stage(still.clone(), still, together)
    alone = stage(still[:4].clone(), still[:4], _step(start, 4, closing))
    torch.testing.assert_close(both.plans[:4], alone.plans, atol=0, rtol=0)
    assert int((~alone.unsafe).sum()) == 1 and bool((~both.unsafe[1]).all())
    torch.testing.assert_close(both.plans[4:], stage(still[4:].clone(), still[4:], _step(start, 4, far)).plans)


def test_a_forward_model_in_another_action_scaling_sees_the_same_physical_actions():
    """The quadrotor's forward model may be trained in per-rotor scaling and its inverse dynamics in
    the action set's coordinates: `RescaledActions` hands the forward model the same physical action."""
    robot = envs.ROBOTS["quadrotor2d"]
    legacy = Normaliser(*robot.state_bounds, *robot.actions.bounding_box)
    current = Normaliser.for_robot(robot)
    seen = []
    rescaled = RescaledActions(lambda state, action: seen.append(action) or state, current, legacy)
    physical = robot.actions.sample(np.random.RandomState(3), 20)
    rescaled(torch.zeros(20, robot.state_dim), current.normalise(torch.as_tensor(physical), "action").float())
    np.testing.assert_allclose(legacy.unnormalise(seen[0].double(), "action").numpy(), physical, rtol=1e-5, atol=1e-7)


def test_the_planner_s_traced_rollout_is_the_forward_model_step_by_step(smoke_models):
    """Traced at the plan's horizon and B rows, the rollout is one graph; it must give what the forward
    model gives one step at a time, bit for bit, at B rows and at the evasive manoeuvres' 16 per episode."""
    models = smoke_models["states"]
    planner = Planner(models, PlannerConfig(method="feasible", batch=4), [0])
    (stage,) = [s for s in planner.safety if isinstance(s, MakeFeasible)]
    network = models.dynamics.network("cpu").eval()
    generator = torch.Generator().manual_seed(0)
    for rows in (4, 32):
        first = torch.randn(rows, ROBOT.state_dim, generator=generator)
        actions = torch.randn(rows, models.horizon - 1, ROBOT.action_dim, generator=generator)
        states = [first]
        with torch.no_grad():
            for t in range(actions.shape[1]):
                states.append(network(states[-1], actions[:, t]))
        assert torch.equal(stage.rollout(first, actions), torch.stack(states, dim=1))
