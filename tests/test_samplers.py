"""The samplers: DDIM against the DDPM it replaces, the distilled model against the sampler it
learns, the method's own sampler, and the planner's guarantees, batching and determinism under
every sampler setting."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import envs
from safediff.config import DiffusionConfig
from safediff.models.schedule import NoiseSchedule
from safediff.planning import Planner, PlannerConfig
from safediff.planning.base import unsafe_regions
from safediff.planning.methods import with_method_defaults
from safediff.planning.regions import segment_distance, signed_distance
from safediff.planning.samplers import DDIM, DDPM, Distilled, Jump

SCHEDULE = NoiseSchedule(DiffusionConfig(steps=20, prediction="epsilon", clip_denoised=True))
ROBOT = envs.ROBOTS["point_mass"]
# Every sampler setting the planner offers: the paper's DDPM, and DDIM with one and two passes, with and without noise.
SAMPLER_SETTINGS = {
    "ddpm": dict(sampler="ddpm", warm_start=2),
    "ddim one pass": dict(sampler="ddim", ddim_steps=1, ddim_level=2, ddim_unguided_last=0),
    "ddim two passes": dict(sampler="ddim", ddim_cold_steps=3),
    "ddim input guided": dict(sampler="ddim", ddim_steps=1, ddim_unguided_last=0, ddim_guide="input"),
    "ddim eta 1": dict(sampler="ddim", ddim_eta=1.0, ddim_unguided_last=1, ddim_steps=2),
    "distilled": dict(sampler="distilled"),
}


def _inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(8, 12, 4, generator=generator), torch.randn(8, 12, 4, generator=generator)


@pytest.mark.parametrize("level", range(20))
def test_ddim_with_eta_one_from_one_level_to_the_next_is_the_ddpm_step(level):
    """DDIM's jump k -> k-1 with eta 1 is DDPM's posterior rearranged, so the two agree to float32
    rounding (about 1e-6 of values of order 1), the clipped x0 included."""
    x, output = _inputs(level)
    ddpm_mean, ddpm_log_variance = DDPM(SCHEDULE).step(x, Jump(level, level - 1), output)
    ddim_mean, ddim_log_variance = DDIM(SCHEDULE, eta=1.0).step(x, Jump(level, level - 1), output)
    torch.testing.assert_close(ddim_mean, ddpm_mean, atol=2e-5, rtol=1e-5)
    if level:  # at level 0 DDPM's variance is 0, floored at 1e-20 by both
        torch.testing.assert_close(ddim_log_variance, ddpm_log_variance, atol=1e-4, rtol=1e-5)


def test_ddim_jumps_land_on_evenly_spaced_levels_and_end_at_the_clean_plan():
    ddim = DDIM(SCHEDULE, eta=0.0)
    assert ddim.jumps(19, 5) == [Jump(19, 15), Jump(15, 11), Jump(11, 7), Jump(7, 3), Jump(3, -1)]
    assert ddim.jumps(2, 1) == [Jump(2, -1)]
    assert ddim.jumps(3, 4) == DDPM(SCHEDULE).jumps(3, 4)  # every level: DDPM's walk
    with pytest.raises(ValueError, match="1 to 4 passes"):
        ddim.jumps(3, 5)
    with pytest.raises(ValueError, match="every level"):
        DDPM(SCHEDULE).jumps(3, 2)


def test_a_deterministic_jump_to_the_clean_plan_is_the_predicted_clean_plan():
    x, output = _inputs(1)
    mean, _ = DDIM(SCHEDULE, eta=0.0).step(x, Jump(7, -1), output)
    torch.testing.assert_close(mean, SCHEDULE.predicted_x0(x, torch.full((8,), 7), output), atol=1e-6, rtol=0)


ULP = float(np.finfo(np.float32).eps)  # float32's unit in the last place, relative


def test_ddim_with_ddpm_s_levels_and_noise_plans_as_ddpm(smoke_models):
    """The planner under DDIM with eta 1 over DDPM's levels (the same passes, guided at the same
    ones) gives DDPM's plans over three control steps: the sampler is the only thing that differs,
    and it is DDPM rearranged, so the two differ by float32 rounding in its arithmetic, an ulp or two a
    pass. The guided passes (s = 100) amplify an error of that size by however much the models make
    them (they are trained in the test run, so by the machine's kernels): the tolerance is measured
    on the same models and steps, as the spread of DDPM's own plans when the state it conditions every
    pass on moves by an ulp either way, times the few float32 operations a DDIM jump rounds in (the
    difference was 1.7 times that spread where it was first measured)."""
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 4})
    observation = env.reset().observation
    shared = PlannerConfig(batch=4, warm_start=3, unguided_last=1)
    ddim = shared.with_settings(sampler="ddim", ddim_eta=1.0, ddim_steps=3, ddim_level=2, ddim_cold_steps=20)
    ddim = ddim.with_settings(ddim_unguided_last=1)
    ddpm = shared.with_settings(sampler="ddpm")
    planners = [Planner(smoke_models["states"], config, [0]) for config in (ddpm, ddim, ddpm, ddpm)]
    spread = difference = 0.0
    for _ in range(3):
        nudged = [{**observation, "state": observation["state"] * (1 + sign * ULP)} for sign in (1, -1)]
        actions = [planner.act([o]) for planner, o in zip(planners, (observation, observation, *nudged))]
        apart = [
            max(np.abs(p.last.plans - planners[0].last.plans).max(), np.abs(a - actions[0]).max())
            for p, a in zip(planners, actions)
        ]
        difference, spread = max(difference, apart[1]), max(spread, *apart[2:])
        observation = env.step(actions[0][0]).observation
    operations = 8  # a DDIM jump's float32 operations beyond DDPM's: coefficients, products and sums
    assert spread > 0  # the nudges reached the plans, so the tolerance is a measure and not zero
    assert difference <= operations * spread, (difference, spread)


def test_feasible_runs_its_distilled_model_or_else_ddim_and_the_other_methods_the_paper_s_ddpm_unless_told(
    smoke_models,
):
    models = smoke_models["states"]
    assert with_method_defaults(PlannerConfig(method="feasible"), models).denoising.sampler == "distilled"
    without = replace(models, distilled=None)
    assert with_method_defaults(PlannerConfig(method="feasible"), without).denoising.sampler == "ddim"
    assert with_method_defaults(PlannerConfig(method="projection"), models).denoising.sampler == "ddpm"
    told = PlannerConfig(method="feasible").with_settings(sampler="ddpm")
    assert with_method_defaults(told, models).denoising.sampler == "ddpm"


@pytest.mark.parametrize("settings", SAMPLER_SETTINGS.values(), ids=SAMPLER_SETTINGS)
def test_feasible_plans_keep_their_guarantees_under_every_sampler(smoke_models, settings):
    """Unflagged plans start at the current state, their first action is in the action set, and
    every step and every segment between steps is outside the enlarged obstacles."""
    config = PlannerConfig(method="feasible", batch=8).with_settings(**settings)
    planner = Planner(smoke_models["states"], config, [0])
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 2})
    observation, flagged = env.reset().observation, 0
    for _ in range(4):
        action = planner.act([observation])
        last, safe = planner.last, ~planner.last.unsafe[0]
        np.testing.assert_allclose(last.plans[0, :, 0, :4], np.broadcast_to(observation["state"], (8, 4)), atol=1e-5)
        assert ROBOT.actions.contains(action[0], tolerance=1e-6)
        regions = unsafe_regions(ROBOT, [observation], last.plans.shape[2], config.margin)
        positions = torch.as_tensor(last.plans[0][safe][None][..., list(ROBOT.position_indices)], dtype=torch.float32)
        assert (signed_distance(positions[:, :, 1:], regions.ahead()) >= -1e-4).all()
        assert (segment_distance(positions, regions) >= -1e-4).all()
        flagged += int((~safe).sum())
        observation = env.step(action[0]).observation
    assert flagged < 4 * 8  # some plans were checked


@pytest.mark.parametrize("settings", SAMPLER_SETTINGS.values(), ids=SAMPLER_SETTINGS)
def test_batched_planning_equals_one_episode_at_a_time_under_every_sampler(smoke_models, settings):
    seeds = [0, 1, 2]
    config = PlannerConfig(method="feasible", batch=16).with_settings(**settings)
    environments = [envs.load("point_mass", "dynamic", task_kwargs={"random": s}) for s in seeds]
    observations = [env.reset().observation for env in environments]
    together = Planner(smoke_models["states"], config, seeds)
    alone = [Planner(smoke_models["states"], config, [s]) for s in seeds]
    for _ in range(2):  # a start from noise, then a warm start
        actions = together.act(observations)
        np.testing.assert_array_equal(actions, np.concatenate([p.act([o]) for p, o in zip(alone, observations)]))
        observations = [env.step(a).observation for env, a in zip(environments, actions)]


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(sampler="euler"), "unknown sampler 'euler'"),
        (dict(ddim_level=20), r"ddim_level must be in \[0, 19\]"),
        (dict(ddim_steps=4, ddim_level=2), r"ddim_steps must be in \[1, 3\]"),
        (dict(ddim_eta=1.5), r"ddim_eta must be a finite number in \[0, 1\]"),
    ],
)
def test_bad_sampler_settings_are_refused_naming_the_range(smoke_models, settings, message):
    with pytest.raises(ValueError, match=message):
        Planner(smoke_models["states"], PlannerConfig(method="feasible").with_settings(**settings))


def test_the_distilled_sampler_takes_one_distilled_pass_from_its_level_and_ddim_s_passes_elsewhere():
    distilled = Distilled(SCHEDULE, eta=0.0, level=3)
    assert distilled.jumps(3, 1) == [Jump(3, -1, distilled=True)]
    assert distilled.jumps(19, 5) == DDIM(SCHEDULE, eta=0.0).jumps(19, 5)  # an episode's first step


def test_the_distilled_sampler_plans_one_pass_of_the_distilled_model_without_guidance(smoke_models, monkeypatch):
    """A warm-started control step takes one network pass, of the distilled model, and no value gradient."""
    planner = Planner(
        smoke_models["states"], PlannerConfig(method="feasible", batch=4).with_settings(sampler="distilled")
    )
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": 1})
    observation = env.reset().observation
    planner.act([observation])  # from noise: DDIM's passes
    passes = []
    for name in ("unet", "distilled"):
        network = getattr(planner.denoiser, name)
        monkeypatch.setattr(planner.denoiser, name, lambda *a, n=network, name=name: passes.append(name) or n(*a))
    value = planner.guidance.value
    monkeypatch.setattr(planner.guidance, "value", lambda *a: passes.append("value") or value(*a))
    planner.act([env.step(np.zeros(2)).observation])
    assert passes == ["distilled"]
    assert "guide" not in planner.last.timings


def test_the_distilled_sampler_needs_a_distilled_model_of_these_models_and_this_sampler(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(method="feasible").with_settings(sampler="distilled")
    with pytest.raises(ValueError, match="needs distilled-states.pt beside the diffusion model"):
        Planner(replace(models, distilled=None), config)
    other_value = replace(models.value, weights={k: v + 1 for k, v in models.value.weights.items()})
    with pytest.raises(ValueError, match="distilled from another diffusion or value model"):
        Planner(replace(models, value=other_value), config)
    with pytest.raises(
        ValueError, match=r"learned another sampler than this configuration's: scale 100.0 \(asked: 50.0\)"
    ):
        Planner(models, config.with_settings(scale=50.0))


def test_guidance_by_the_cost_to_go_is_refused_with_the_distilled_sampler_and_guides_a_ddpm_one(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(method="feasible").with_settings(sampler="distilled", guide_by="cost-to-go")
    with pytest.raises(ValueError, match="the distilled sampler takes no guidance: pass --sampler ddpm"):
        Planner(models, config)
    planner = Planner(models, config.with_settings(sampler="ddpm"))
    env = envs.load("point_mass", "static", task_kwargs={"random": 0})
    planner.act([env.reset().observation])
    assert planner.guidance.cost_to_go is not None and "guide" in planner.last.timings
