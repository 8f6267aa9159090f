"""Distillation: the distilled model starts as the U-Net it is distilled from, the sampler it
learns is the planner's own denoising, training brings it closer to that sampler's plans, and
`safediff train distilled` reads its teacher where it is told to."""

import numpy as np
import pytest
import torch

import envs
from safediff.cli import main
from safediff.config import UNetConfig, preset
from safediff.data.dataset import Dataset
from safediff.models.checkpoint import Checkpoint
from safediff.models.networks import GoalConditionedUNet, TemporalUNet
from safediff.planning import Planner, PlannerConfig
from safediff.planning.base import prepare
from safediff.planning.distillation import AtLevel, GuidedSampler
from safediff.training.trainer import Distillation, Rows, Teacher
from safediff.models.schedule import NoiseSchedule

SMOKE = preset("smoke")


@pytest.mark.parametrize("channels, width", [(4, 8), (8, 8)], ids=["skip convolution", "identity skip"])
def test_the_distilled_model_starts_as_the_u_net_it_is_distilled_from(channels, width):
    """Whatever the goal: its channels are read with zero weights (a skip the U-Net did not need, where
    its input has as many channels as its width, starts as the identity); and read once training
    moves those weights."""
    torch.manual_seed(0)
    config = UNetConfig(width=width, multipliers=(1, 2))
    unet, student = TemporalUNet(channels, config).eval(), GoalConditionedUNet(channels, config).eval()
    student.start_from(unet)
    x, goals, steps = torch.randn(5, 12, channels), 3 * torch.randn(5, 2), torch.tensor([0, 3, 7, 12, 19])
    torch.testing.assert_close(student(x, goals, steps), unet(x, steps), atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        student.unet.encoder.levels[0][0].first[0].weight[:, -2:].normal_()  # the goal's channels
        assert not torch.allclose(student(x, goals, steps), student(x, goals.flip(0), steps), atol=1e-3)


def test_the_distilled_model_at_its_level_traced_is_the_model_at_that_level(smoke_models):
    """Its step embedding computed once for the batch and folded into the traced network: the same
    numbers to float32 rounding."""
    network = smoke_models["states"].distilled.network()
    x, goals = torch.randn(6, smoke_models["states"].horizon, 4), torch.randn(6, 2)
    traced = prepare(AtLevel(network, 3), (x, goals), trace=True, freeze=True)
    with torch.no_grad():
        torch.testing.assert_close(traced(x, goals), network(x, goals, torch.full((6,), 3)), atol=1e-5, rtol=1e-5)


def test_the_sampler_distilled_is_the_planner_s_denoising_without_safety_stages(smoke_models):
    """The planner's first control step under DDIM (eta 0) from noise, with no safety stage
    (`diffuser`), makes the plans the guided sampler makes from the same noise: they share the
    U-Net, the guidance and the first state fixed at every pass. (The planner adds the floor of
    DDIM's variance, 1e-10 of the noise, at each pass: hence the tolerance.)"""
    models = smoke_models["states"]
    config = PlannerConfig(method="diffuser", batch=4).with_settings(
        sampler="ddim", ddim_cold_steps=4, ddim_level=19, ddim_steps=4
    )
    observation = envs.load("point_mass", "static", task_kwargs={"random": 3}).reset().observation
    planner = Planner(models, config, [7])
    planner.act([observation])
    sampler = GuidedSampler(models, config)
    noise = torch.randn(4, models.horizon, 4, generator=torch.Generator().manual_seed(7))
    normaliser = models.diffusion.normaliser
    noise[:, 0] = torch.as_tensor(normaliser.normalise(observation["state"], "state"), dtype=torch.float32)
    goals = torch.as_tensor(observation["goal"] * models.value.extra["goal_scale"], dtype=torch.float32).repeat(4, 1)
    plans = normaliser.unnormalise(sampler(noise, goals).double(), "state").numpy()
    np.testing.assert_allclose(planner.last.plans[0], plans, atol=1e-5)


def test_distillation_brings_the_model_closer_to_the_sampler_s_plans(smoke_models, data_file):
    """On held-out windows: the trained model's plans are nearer the sampler's than the U-Net's own
    one-pass jump (where it started) is."""
    models, robot = smoke_models["states"], envs.ROBOTS["point_mass"]
    rows = Rows.of(robot, Dataset.load(data_file), models.horizon, NoiseSchedule(SMOKE.diffusion), torch.device("cpu"))
    objective = Distillation(rows, "states", Teacher(models.diffusion_path.parent))
    started = GoalConditionedUNet(4, UNetConfig(**models.distilled.config["unet"])).eval()
    objective.start(started)
    test = Dataset.load(data_file).windows(models.horizon, test=True)
    batch = objective.draw(torch.as_tensor(test[:256]), np.random.default_rng(5), torch.Generator().manual_seed(5))
    with torch.no_grad():
        assert objective.loss(models.distilled.network(), batch) < objective.loss(started, batch)


def test_safediff_train_distilled_learns_from_the_teacher_folder_it_is_given(smoke_models, data_file, tmp_path, capsys):
    teacher = smoke_models["states"].diffusion_path.parent
    args = ["train", "distilled", "--robot", "point_mass", "--preset", "smoke", "--data", str(data_file)]
    assert main([*args, "--out", str(tmp_path / "alone")]) == 2  # no diffusion model there to learn from
    assert "its teacher folder (--teacher, default --out)" in capsys.readouterr().err
    assert not (tmp_path / "alone" / "distilled-states.pt").exists()
    assert main([*args, "--out", str(tmp_path / "student"), "--teacher", str(teacher), "--steps", "5"]) == 0
    student = Checkpoint.load(tmp_path / "student" / "distilled-states.pt", kind="distilled")
    assert student.extra["teacher"] == smoke_models["states"].distilled.extra["teacher"]
    assert student.extra["sampler"]["ddim_level"] == PlannerConfig().denoising.ddim_level


def test_a_boosted_teacher_guides_more_strongly_and_records_the_planners_settings(smoke_models):
    """The boost multiplies the guidance scale and nothing else, and the model it teaches stands in for the
    planner at the planner's own settings (what the planner checks)."""
    models = smoke_models["states"]
    config = PlannerConfig(method="feasible")
    noise = torch.randn(4, models.horizon, 4, generator=torch.Generator().manual_seed(3))
    goals = torch.full((4, 2), 0.5)
    boosted = GuidedSampler(models, config, guidance_boost=2.0)
    stronger = GuidedSampler(models, config.with_settings(scale=2 * config.scale))
    plain = GuidedSampler(models, config)
    assert torch.equal(boosted(noise.clone(), goals), stronger(noise.clone(), goals))
    assert not torch.allclose(boosted(noise.clone(), goals), plain(noise.clone(), goals))
    assert boosted.settings == plain.settings and boosted.settings["scale"] == config.scale


def test_safediff_train_distilled_records_its_guidance_boost(smoke_models, data_file, tmp_path, capsys):
    teacher = smoke_models["states"].diffusion_path.parent
    args = ["train", "distilled", "--robot", "point_mass", "--preset", "smoke", "--data", str(data_file)]
    args += ["--teacher", str(teacher), "--steps", "5"]
    for boost in ("0", "-1"):
        assert main([*args, "--out", str(tmp_path / "none"), "--guidance-boost", boost]) == 2
        assert f"it must be > 0, not {float(boost)}" in capsys.readouterr().err and not (tmp_path / "none").exists()
    value = ["train", "value", "--robot", "point_mass", "--preset", "smoke", "--data", str(data_file)]
    assert main([*value, "--out", str(tmp_path / "none"), "--guidance-boost", "2"]) == 2
    assert "value learns from no teacher" in capsys.readouterr().err and not (tmp_path / "none").exists()
    assert main([*args, "--out", str(tmp_path / "student"), "--guidance-boost", "2"]) == 0
    student = Checkpoint.load(tmp_path / "student" / "distilled-states.pt", kind="distilled")
    assert student.extra["guidance_boost"] == 2.0
    assert student.extra["sampler"] == smoke_models["states"].distilled.extra["sampler"]  # the planner's
    assert "guidance_boost" not in smoke_models["states"].distilled.extra  # unboosted: as before the boost
