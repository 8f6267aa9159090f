"""Networks, training and checkpoints on the smoke preset."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

import envs
from safediff.models.checkpoint import Checkpoint, Models, channels
from safediff.cli import main
from safediff.config import PRESETS, TRAJECTORY_KINDS, DataConfig, TrainConfig, preset
from safediff.data.dataset import Dataset, collect
from safediff.models.schedule import NoiseSchedule
from safediff.models.networks import TemporalUNet, ValueNetwork
from safediff.models.errors import first_step_gaps, inverse_dynamics_errors
from safediff.models.normaliser import Normaliser
from safediff.paths import robot_checkpoints
from safediff.planning import Planner, PlannerConfig
from safediff.training.trainer import train

SMOKE = preset("smoke")


@pytest.mark.parametrize("horizon", [20, 40, 16, 13])
@pytest.mark.parametrize("trajectory", TRAJECTORY_KINDS)
@pytest.mark.parametrize("size", ["cpu", "paper"])
def test_unet_keeps_the_shape_for_any_horizon(horizon, trajectory, size):
    robot = envs.ROBOTS["quadrotor2d"]
    config = PRESETS[size]
    net = TemporalUNet(channels(robot, trajectory), config.unet)
    x = torch.randn(3, horizon, channels(robot, trajectory))
    assert net(x, torch.tensor([0, 5, 19])).shape == x.shape
    value = ValueNetwork(robot.state_dim, horizon, config.value)
    assert value(x[..., : robot.state_dim], torch.zeros(3, 2), torch.tensor([0, 5, 19])).shape == (3,)


@pytest.mark.parametrize("prediction", ["x0", "epsilon"])
def test_schedule_recovers_x0_from_a_perfect_prediction(prediction):
    config = replace(SMOKE.diffusion, prediction=prediction, clip_denoised=False)
    schedule = NoiseSchedule(config)
    x0, noise = torch.randn(20, 8, 3), torch.randn(20, 8, 3)
    steps = torch.arange(20)
    noisy = schedule.noise(x0, steps, noise)
    torch.testing.assert_close(
        schedule.predicted_x0(noisy, steps, schedule.target(x0, noise)), x0, atol=1e-4, rtol=1e-4
    )
    assert torch.all(schedule.betas[1:] >= schedule.betas[:-1]) and schedule.alphas_cumprod[-1] < 0.01
    mean, _ = schedule.posterior(x0, noisy, steps)
    assert torch.all(
        (mean - x0).abs().mean(dim=(1, 2)) <= (noisy - x0).abs().mean(dim=(1, 2)) + 1e-6
    )  # a step toward x0


def test_paper_sized_unet_has_the_reference_parameter_count():
    net = TemporalUNet(4, PRESETS["paper"].unet)
    assert abs(sum(p.numel() for p in net.parameters()) - 3.95e6) < 0.05e6


@pytest.fixture(scope="module")
def point_mass_data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "point_mass.npz"
    robot = envs.ROBOTS["point_mass"]
    collect(robot, replace(SMOKE.data, trajectories=600), SMOKE.horizon(robot), seed=0, progress=False).save(path)
    return Dataset.load(path)


@pytest.mark.parametrize(
    "kind, trajectory, prediction",
    [
        ("diffusion", "states", "x0"),
        ("diffusion", "states", "epsilon"),
        ("diffusion", "states-actions", "x0"),
        ("value", None, "x0"),
    ],
)
def test_training_loss_falls_on_smoke(kind, trajectory, prediction, point_mass_data, tmp_path):
    settings = replace(SMOKE, diffusion=replace(SMOKE.diffusion, prediction=prediction))
    checkpoint = train(
        kind, envs.ROBOTS["point_mass"], settings, point_mass_data, tmp_path, trajectory=trajectory, progress=False
    )
    log = np.genfromtxt(
        tmp_path / f"{'diffusion-' + trajectory if trajectory else kind}.csv", delimiter=",", names=True
    )
    assert log["train_loss"][-1] < log["train_loss"][0]
    assert checkpoint.held_out_loss == log["held_out_loss"].min()
    assert (tmp_path / f"{'diffusion-' + trajectory if trajectory else kind}.png").stat().st_size > 0


def _held_out_transition_model(kind: str, data, folder):
    """A transition model trained briefly on the point mass, and the held-out transitions, normalised."""
    robot = envs.ROBOTS["point_mass"]
    quick = replace(
        SMOKE,
        training={
            **SMOKE.training,
            kind: TrainConfig(
                steps=1500, batch=256, learning_rate=2e-3, ema_decay=0.99, ema_every=1, eval_every=500, eval_windows=512
            ),
        },
    )
    network = train(kind, robot, quick, data, folder, progress=False).network()
    normaliser = Normaliser.for_robot(robot)
    states, actions = (
        torch.as_tensor(normaliser.normalise(v.astype(np.float64), which), dtype=torch.float32)
        for v, which in ((data.states, "state"), (data.actions, "action"))
    )
    return network, normaliser, data.windows(2, test=True), states, actions


def test_inverse_dynamics_recovers_held_out_point_mass_actions(point_mass_data, tmp_path):
    network, normaliser, first, states, _ = _held_out_transition_model("inverse-dynamics", point_mass_data, tmp_path)
    with torch.no_grad():
        predicted = normaliser.unnormalise(
            network(states[first], states[first + 1]).numpy().astype(np.float64), "action"
        )
    error = np.abs(predicted - point_mass_data.actions[first])
    assert error.mean() < 0.05, f"mean error {error.mean():.4f} m/s^2"


def test_forward_dynamics_recovers_held_out_point_mass_transitions(point_mass_data, tmp_path):
    network, normaliser, first, states, actions = _held_out_transition_model("dynamics", point_mass_data, tmp_path)
    with torch.no_grad():
        predicted = normaliser.unnormalise(network(states[first], actions[first]).numpy().astype(np.float64), "state")
    error = np.abs(predicted - point_mass_data.states[first + 1])
    # One step moves a position by at most 0.1 * 5 + 0.5 * 5 * 0.1^2 = 0.525 m and a velocity by 0.5 m/s.
    assert error.mean() < 0.01, f"mean error {error.mean():.4f} (m, m/s)"


def test_checkpoint_round_trip_and_mismatch_errors(point_mass_data, tmp_path):
    checkpoint = train("value", envs.ROBOTS["point_mass"], SMOKE, point_mass_data, tmp_path, progress=False)
    path = tmp_path / "value.pt"
    loaded = Checkpoint.load(path, kind="value", robot="point_mass", horizon=SMOKE.horizon(envs.ROBOTS["point_mass"]))
    assert loaded.dataset == point_mass_data.fingerprint and loaded.step == checkpoint.step
    for key, weight in checkpoint.weights.items():
        assert torch.equal(weight, loaded.network().state_dict()[key])
    with pytest.raises(ValueError, match="robot is 'point_mass', not 'quadrotor2d'"):
        Checkpoint.load(path, robot="quadrotor2d")
    with pytest.raises(ValueError, match="horizon"):
        Checkpoint.load(path, horizon=40)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="corrupt.pt"):
        Checkpoint.load(corrupt)
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        Checkpoint.load(tmp_path / "absent.pt")


def test_resume_extends_a_run_and_refuses_another_configuration(point_mass_data, tmp_path):
    robot = envs.ROBOTS["point_mass"]
    value = SMOKE.training["value"]

    def with_steps(steps, **changes):
        return replace(SMOKE, training={**SMOKE.training, "value": replace(value, steps=steps, **changes)})

    train("value", robot, with_steps(40), point_mass_data, tmp_path, progress=False)
    with pytest.raises(ValueError, match="another configuration"):
        train(
            "value",
            robot,
            with_steps(60, learning_rate=value.learning_rate / 2),
            point_mass_data,
            tmp_path,
            resume=True,
            progress=False,
        )
    with pytest.raises(ValueError, match="at step 40, past the 20 steps"):
        train("value", robot, with_steps(20), point_mass_data, tmp_path, resume=True, progress=False)
    train("value", robot, with_steps(60), point_mass_data, tmp_path, resume=True, progress=False)
    log = (tmp_path / "value.csv").read_text().splitlines()
    assert [int(row.split(",")[0]) for row in log[1:]] == list(range(value.eval_every, 61, value.eval_every))


def test_collect_and_train_from_the_command_line_and_evaluate_reads_the_preset_trained(tmp_path, monkeypatch, capsys):
    """What `train --preset smoke` writes (runs/smoke/<robot>) is what `evaluate --preset smoke` reads, and
    a model missing there is named with the command that trains it."""
    monkeypatch.chdir(tmp_path)
    data = tmp_path / "quad.npz"
    collecting = ["collect", "--robot", "quadrotor2d", "--preset", "smoke", "--trajectories", "80", "--seed", "1"]
    assert main([*collecting, "--out", str(data)]) == 0
    assert Dataset.load(data).trajectories == 80
    for model in (
        ["diffusion"],
        ["diffusion", "--trajectory", "states-actions"],
        ["value"],
        ["inverse-dynamics"],
        ["dynamics"],
    ):
        assert main(["train", *model, "--robot", "quadrotor2d", "--preset", "smoke", "--data", str(data)]) == 0
    folder = Path("runs/smoke/quadrotor2d")
    names = {p.name for p in folder.glob("*.pt")}
    assert {
        "diffusion-states.pt",
        "diffusion-states-actions.pt",
        "value.pt",
        "inverse-dynamics.pt",
        "dynamics.pt",
    } <= names
    evaluate = ["evaluate", "--robot", "quadrotor2d", "--preset", "smoke", "--episodes", "1", "--max-steps", "2"]
    assert main([*evaluate, "--json", "out.json"]) == 0
    assert json.loads(Path("out.json").read_text())["checkpoint"] == str(folder / "diffusion-states.pt")
    (folder / "value.pt").unlink()
    capsys.readouterr()
    assert main(evaluate) == 2
    assert "`safediff train value --robot quadrotor2d --preset smoke`" in capsys.readouterr().err
    assert main(["evaluate", "--robot", "point_mass", "--preset", "smoke"]) == 2
    error = capsys.readouterr().err
    assert "runs/smoke/point_mass" in error and "safediff train diffusion --robot point_mass --preset P" in error
    assert main(["train", "value", "--robot", "point_mass", "--preset", "smoke", "--data", str(data)]) == 2
    assert "quadrotor2d" in capsys.readouterr().err


def test_shipped_inverse_dynamics_recovers_fresh_transitions_within_one_percent(shipped_robot):
    robot_name = shipped_robot
    """The shipped w/ ID models decode every plan's first action, so their error bounds how well a
    plan is tracked: mean |error| under 1 % of each action-set coordinate's range (quadrotor:
    total thrust 0.0049 N, thrust difference 0.0002 N) on trajectories simulated with another seed.
    The quadrotor's model trained in per-rotor coordinates erred by 5.4 % and 4.0 % here."""
    robot = envs.ROBOTS[robot_name]
    folder = robot_checkpoints(robot_name)
    checkpoint = Checkpoint.load(folder / "inverse-dynamics.pt", kind="inverse-dynamics", robot=robot_name)
    horizon = Checkpoint.load(folder / "diffusion-states.pt").horizon
    fresh = collect(
        robot, DataConfig(trajectories=60, test_fraction=0.5, parallel=512), horizon, seed=2026, progress=False
    )
    error = inverse_dynamics_errors(checkpoint, fresh).mean(axis=0)
    span = robot.actions.high - robot.actions.low
    assert np.all(error < 0.01 * span), f"mean |error| {error} against ranges {span} in the action set's coordinates"


def test_shipped_state_action_plans_follow_from_their_first_action(shipped_robot):
    robot_name = shipped_robot
    """A w/o ID planner executes its plan's first action: the shipped state-action model's plans
    (the raw model, no safety stage, first control step) must put their second position where that
    action takes the robot, within 0.1 m in median (the quadrotor's 10 000-step model: 1.8 m)."""
    folder = robot_checkpoints(robot_name)
    models = Models.load(folder, robot_name, "states-actions")
    seeds = list(range(8))
    planner = Planner(models, PlannerConfig(method="diffuser"), seeds)
    planner.act([envs.load(robot_name, "empty", task_kwargs={"random": s}).reset().observation for s in seeds], seeds)
    plans = planner.last.plans.reshape(-1, *planner.last.plans.shape[2:])
    gaps = first_step_gaps(models.robot, plans)
    assert np.median(gaps) < 0.1, f"median gap {np.median(gaps):.3f} m, p90 {np.percentile(gaps, 90):.3f} m"
