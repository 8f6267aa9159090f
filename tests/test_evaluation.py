"""Closed-loop evaluation, reproduction and bad worlds, on smoke models."""

import json
import re
from dataclasses import replace

import imageio_ffmpeg
import numpy as np
import pytest

import envs
from envs import Layout, Obstacle, ObstacleSchedule
from safediff.cli import main
from safediff.evaluation.episodes import evaluate, run_episodes
from safediff.planning import METHODS, MPCSettings, PlannerConfig, Policy, get_method
from safediff.reproduce.config import SAFETY_METHODS, ReproduceConfig
from safediff.reproduce.driver import reproduce
from safediff.reproduce.tables import wilson

# Wiring, not numbers: short episodes, and networks run as they are (tracing one costs more than these episodes).
CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False, mpc=MPCSettings(samples=32, mpc_iterations=1))
SHORT = 12  # control steps: smoke models rarely reach a goal, and full-length episodes only cost time


def test_batched_evaluation_equals_episodes_run_one_at_a_time(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(batch=16, warm_start=2)  # the default B: kernels choose their summation order by shape
    together = run_episodes(models, "dynamic", config, episodes=3, seed=5, max_steps=30, progress=False)
    alone = [
        run_episodes(models, "dynamic", config, episodes=1, seed=5 + e, max_steps=30, progress=False)[0]
        for e in range(3)
    ]
    assert [(r.seed, r.outcome, r.steps) for r in together] == [(r.seed, r.outcome, r.steps) for r in alone]
    assert [r.min_clearance for r in together] == [r.min_clearance for r in alone]


def test_summary_has_the_protocol_metrics(smoke_models):
    summary = evaluate(
        smoke_models["states"],
        "static",
        replace(CONFIG, method="diffuser"),
        episodes=2,
        max_steps=SHORT,
        progress=False,
    )
    assert (
        summary["method"] == "diffuser" and summary["settings"]["method"] == "diffuser" and summary["kind"] == "states"
    )
    for key in (
        "success_rate",
        "mean_timesteps",
        "collisions",
        "out_of_bounds",
        "timeouts",
        "min_clearance",
        "min_clearance_substeps",
    ):
        assert key in summary
    assert summary["min_clearance_substeps"] <= summary["min_clearance"]
    rows = summary["per_episode"]
    assert (
        summary["tracking_error_m"]["max"]
        == max(r["tracking_error_max"] for r in rows)
        >= summary["tracking_error_m"]["median"]
        > 0
    )
    assert (
        set(summary["latency_ms"]) == {"median", "p95", "planned_together"}
        and summary["latency_ms"]["p95"] >= summary["latency_ms"]["median"] > 0
    )
    limit = summary["episode_limit"]
    assert limit == SHORT
    failed = [r for r in summary["per_episode"] if r["outcome"] != "success"]
    assert summary["mean_timesteps"] == pytest.approx(
        np.mean([limit if r in failed else r["steps"] for r in summary["per_episode"]])
    )


def _episode(models, layout: Layout):
    env = envs.load("point_mass", "static", task_kwargs={"layout": layout, "max_steps": SHORT})
    policy, time_step = Policy(models, CONFIG, seed=0), env.reset()
    while not time_step.last():
        time_step = env.step(policy.act(time_step.observation))
    return env.task.outcome, policy.last


def test_plans_toward_a_goal_behind_an_obstacle_stay_out_of_it(smoke_models):
    layout = Layout(ObstacleSchedule([Obstacle.box((1.0, 0.0), (0.5, 0.5))]), start=(-1.0, 0.0), goal=(1.7, 0.0))
    outcome, last = _episode(smoke_models["states"], layout)
    assert outcome is not None
    assert np.all(last.clearance_after[~last.unsafe] >= CONFIG.margin - 1e-3)


def test_evaluate_command_writes_videos(smoke_models, tmp_path, capsys):
    folder = smoke_models["states"].diffusion_path.parent
    args = [
        "evaluate",
        "--robot",
        "point_mass",
        "--episodes",
        "2",
        "--batch",
        "2",
        "--warm-start",
        "2",
        "--max-steps",
        str(SHORT),
        "--models",
        str(folder),
    ]
    assert main([*args, "--video", str(tmp_path), "--video-episodes", "2"]) == 0
    videos = sorted(tmp_path.glob("*.mp4"))
    assert [v.name for v in videos] == [
        "point_mass-dynamic-projection-states-seed0.mp4",
        "point_mass-dynamic-projection-states-seed1.mp4",
    ]
    assert imageio_ffmpeg.count_frames_and_secs(str(videos[0]))[0] >= 2
    assert main([*args, "--video", str(tmp_path), "--video-episodes", "3"]) == 2
    assert "--video-episodes must be in [0, 2]" in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_writes_the_table_and_figures_and_keeps_finished_cells(smoke_models, tmp_path):
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    config = ReproduceConfig(
        "test", episodes=1, sweep_episodes=1, robots=("point_mass",), scales=(1, 100), batches=(1, 2), max_steps=SHORT
    )
    written = reproduce(config, tmp_path, checkpoints, CONFIG, progress=False)
    assert [p.name for p in written[:5]] + [p.name for p in written[-1:]] == [
        "table_iii.md",
        "table_iii_unmoved.md",
        "fig2_projection_vs_diffuser.png",
        "safety.md",
        "fig1_scale_and_batch.png",
        "index.html",
    ]
    videos = [p for p in written if p.parent == tmp_path / "videos"]
    assert [p.name.split("-")[2] for p in videos] == list(SAFETY_METHODS)  # one per method, named after its cell
    assert all(p.suffix == ".mp4" for p in written[5:-1])
    failures = [p for p in written if p.parent == tmp_path / "videos" / "failures"]
    assert len(videos) + len(failures) == len(written) - 6
    table = (tmp_path / "table_iii.md").read_text()
    assert "fewer than the protocol's 100" in table and table.count("| point_mass |") == 4 and "| 0.99 |" in table
    assert re.search(r"\| \d\.\d\d \[\d\.\d\d, \d\.\d\d\] \|", table)  # every success rate with its interval
    safety = (tmp_path / "safety.md").read_text()
    assert [line.split(" | ")[2] for line in safety.splitlines() if line.startswith("| point_mass")] == [
        "diffuser",
        "projection",
        "cbf",
        "feasible",
        "mppi",
        "oracle",
        "projection, unmoved",
    ] * 2
    runs = sorted((tmp_path / "runs").glob("*.json"))
    assert (
        len(runs) == 4 + 4 + 3 + 8 + 1 + 3
    )  # Table III twice (two selections); Fig. 2, the safety table and Fig. 1, less the cells shared with those before
    assert "selection unmoved" in (tmp_path / "table_iii_unmoved.md").read_text()
    page = (tmp_path / "index.html").read_text()
    shown = set()
    for cell in runs:  # the first episode of each way its episodes failed, linked beside the cell
        first = {}
        for episode in json.loads(cell.read_text())["per_episode"]:
            if episode["outcome"] != "success":
                first.setdefault(episode["outcome"], episode["seed"])
        for outcome, seed in first.items():
            video = tmp_path / "videos" / "failures" / f"{cell.stem}-seed{seed}.mp4"
            assert video in failures and f"href='videos/failures/{video.name}'>{outcome}, seed {seed}" in page
            shown.add(video)
    assert shown == set(failures) and failures  # the smoke models' short episodes time out
    stamps = {p: p.stat().st_mtime_ns for p in [*runs, *videos, *failures]}
    reproduce(config, tmp_path, checkpoints, CONFIG, progress=False)
    assert {p: p.stat().st_mtime_ns for p in [*runs, *videos, *failures]} == stamps  # nothing run or recorded again
    saved = json.loads(runs[0].read_text())
    assert (
        saved["episodes"] == 1
        and saved["key"]["episode_limit"] == SHORT
        and saved["key"]["models"] == replace(smoke_models["states"], dynamics=None).fingerprint
    )


def test_the_safety_table_covers_every_method_of_the_package():
    """Every method the package declares, and none installed from outside it (an entry point's)."""
    assert sorted(SAFETY_METHODS) == sorted(name for name in METHODS if get_method(name).source is None)


def test_the_wilson_interval_matches_its_formula_and_holds_the_rate():
    assert wilson(82, 100) == pytest.approx((0.7330, 0.8830), abs=5e-4)  # the score interval, z = 1.96
    assert wilson(0, 20)[0] == 0.0 and wilson(20, 20)[1] == 1.0 and 0.8 < wilson(20, 20)[0] < 0.9
    for successes in range(0, 21):
        low, high = wilson(successes, 20)
        assert low <= successes / 20 <= high
