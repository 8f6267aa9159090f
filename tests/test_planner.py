"""The planner on smoke models: first state, warm start, projection guarantees, determinism, batching."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import envs
from safediff.models.checkpoint import Models
from safediff.planning import Planner, PlannerConfig, Policy
from safediff.planning.denoising import shift_plans

CONFIG = PlannerConfig(batch=4, warm_start=4)


def _env(seed: int):
    env = envs.load("point_mass", "dynamic", task_kwargs={"random": seed})
    return env, env.reset().observation


@pytest.mark.parametrize("trajectory", ["states", "states-actions"])
def test_plans_start_at_the_current_state_and_respect_the_margin(smoke_models, trajectory):
    env, observation = _env(1)
    policy = Policy(smoke_models[trajectory], CONFIG, seed=0)
    for _ in range(3):
        action = policy.act(observation)
        last = policy.last
        np.testing.assert_allclose(last.plans[:, :, 0, :4], np.broadcast_to(observation["state"], (1, 4, 4)), atol=1e-5)
        safe = ~last.unsafe
        assert np.all(last.clearance_after[safe] >= CONFIG.margin - 1e-3)
        assert envs.ROBOTS["point_mass"].actions.contains(action)
        if trajectory == "states-actions":
            assert np.all(envs.ROBOTS["point_mass"].actions.contains(last.plans[..., 4:], tolerance=1e-5))
        observation = env.step(action).observation


def test_the_diffuser_baseline_does_not_project(smoke_models):
    env, observation = _env(2)
    policy = Policy(smoke_models["states"], replace(CONFIG, method="diffuser"), seed=0)
    policy.act(observation)
    np.testing.assert_array_equal(policy.last.clearance_before, policy.last.clearance_after)


def test_warm_start_shifts_the_previous_plans():
    plans = torch.arange(2 * 5 * 3, dtype=torch.float32).reshape(2, 5, 3)
    shifted = shift_plans(plans)
    torch.testing.assert_close(shifted[:, :4], plans[:, 1:])
    torch.testing.assert_close(shifted[:, 4], plans[:, 4])


def test_warm_from_chosen_starts_that_many_plans_from_the_executed_one_and_the_rest_from_their_own(smoke_models):
    """The first control step is the same either way; what the next starts from differs only there."""
    _, observation = _env(4)
    own, following = (
        Planner(smoke_models["states"], replace(CONFIG, warm_from_chosen=chosen), [5]) for chosen in (0, 2)
    )
    np.testing.assert_array_equal(own.act([observation]), following.act([observation]))
    before, after, chosen = own.warm_start.previous[0], following.warm_start.previous[0], int(own.last.chosen[0])
    torch.testing.assert_close(after[:2], before[chosen].expand(2, -1, -1), atol=0, rtol=0)
    torch.testing.assert_close(after[2:], before[2:], atol=0, rtol=0)


def test_same_seed_same_actions(smoke_models):
    runs = []
    for _ in range(2):
        env, observation = _env(3)
        policy, actions = Policy(smoke_models["states"], CONFIG, seed=7), []
        for _ in range(3):
            actions.append(policy.act(observation))
            observation = env.step(actions[-1]).observation
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_batched_planning_equals_planning_one_episode_at_a_time(smoke_models):
    seeds = [0, 1, 2]
    pairs = [_env(s) for s in seeds]
    config = replace(CONFIG, batch=16)  # the default B: kernels choose their summation order by shape
    together = Planner(smoke_models["states"], config, seeds).act([o for _, o in pairs])
    alone = np.concatenate([Planner(smoke_models["states"], config, [s]).act([o]) for s, (_, o) in zip(seeds, pairs)])
    np.testing.assert_array_equal(together, alone)


@pytest.mark.parametrize("trajectory", ["states", "states-actions"])
def test_the_planner_s_traced_networks_compute_what_the_networks_do(smoke_models, trajectory):
    """The trace is not checked at each planner's start (`safediff.planning.base.prepare`): here, once,
    on other inputs than it was traced with (B 3 against the planner's 4). Freezing folds constants, so
    the sums may round otherwise: a float32 ulp (1.2e-7) per layer of the U-Net's 20 or so."""
    models = smoke_models[trajectory]
    planner = Planner(models, CONFIG, [0])
    generator = torch.Generator().manual_seed(0)
    plans = torch.randn(3, models.horizon, planner.channels, generator=generator)
    levels, goals = torch.tensor([0, 5, 19]), torch.randn(3, 2, generator=generator)
    states = plans[..., : planner.state_dim]
    pairs = [
        (planner.unet, models.diffusion.network(), (plans, levels)),
        (planner.value, models.value.network(), (states, goals, levels)),
    ]
    if models.inverse_dynamics is not None:
        pairs.append((planner.first_action.inverse, models.inverse_dynamics.network(), (states[:, 0], states[:, 1])))
    with torch.no_grad():
        for traced, network, inputs in pairs:
            expected = network.eval()(*inputs)
            torch.testing.assert_close(traced(*inputs), expected, rtol=0, atol=32 * 1.2e-7 * expected.abs().max())


def test_out_of_range_settings_say_the_valid_range(smoke_models):
    with pytest.raises(ValueError, match=r"warm_start must be in \[0, 20\]"):
        Planner(smoke_models["states"], replace(CONFIG, warm_start=25))
    with pytest.raises(ValueError, match="scale"):
        Planner(smoke_models["states"], replace(CONFIG, scale=-1.0))
    with pytest.raises(ValueError, match=r"batch must be in \[1"):
        Planner(smoke_models["states"], replace(CONFIG, batch=0))


def test_models_for_another_robot_are_refused(smoke_models):
    folder = smoke_models["states"].diffusion_path.parent
    with pytest.raises(ValueError, match="robot is 'point_mass', not 'quadrotor2d'"):
        Models.load(folder, "quadrotor2d")


def test_evaluate_command_writes_the_summary(smoke_models, tmp_path, capsys):
    import json

    from safediff.cli import main

    folder = smoke_models["states"].diffusion_path.parent
    out = tmp_path / "result.json"
    code = main(
        [
            "evaluate",
            "--robot",
            "point_mass",
            "--scenario",
            "dynamic",
            "--episodes",
            "2",
            "--batch",
            "2",
            "--warm-start",
            "2",
            "--models",
            str(folder),
            "--json",
            str(out),
        ]
    )
    assert code == 0
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 2 and 0 <= summary["success_rate"] <= 1
    assert (
        summary["collisions"] + summary["out_of_bounds"] + summary["timeouts"] + round(2 * summary["success_rate"]) == 2
    )
    assert [e["seed"] for e in summary["per_episode"]] == [0, 1]
    assert main(["evaluate", "--robot", "quadrotor2d", "--models", str(folder), "--episodes", "1"]) == 2
    assert "quadrotor2d" in capsys.readouterr().err
