"""`safediff demo`: the dynamic scenario for both robots, projection vs the Diffuser baseline.

For each robot: a few episodes with each method (batched evaluation), a table of the results,
and a side-by-side video of one seed (projection left, Diffuser right): the first seed on
which the two methods end differently, or the first seed when they never do.
"""

from __future__ import annotations

from pathlib import Path

from envs.video import write_video
from safediff.evaluate import evaluate
from safediff.paths import check_output_folder, check_replaceable
from safediff.checkpoint import Models
from safediff.planning import PlannerConfig
from safediff.reproduce import PAPER_ROBOTS
from safediff.videos import comparison

DEMO_SCENARIO = "dynamic"
DEMO_METHODS = ("projection", "diffuser")  # left and right of the video


def _showcase_seed(results: dict[str, dict]) -> int:
    episodes = zip(*(results[m]["per_episode"] for m in DEMO_METHODS))
    differing = [rows[0]["seed"] for rows in episodes if len({r["outcome"] for r in rows}) > 1]
    return differing[0] if differing else results[DEMO_METHODS[0]]["per_episode"][0]["seed"]


def demo(
    episodes: int,
    out: Path,
    checkpoints: Path,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
    gif: bool = True,
    robots: tuple[str, ...] = PAPER_ROBOTS,
    max_steps: int | None = None,
    overwrite: bool = False,
) -> tuple[str, list[str], list[Path]]:
    """A Markdown table of the results, a line per video saying what it shows, and the files written.

    Every input is checked before any episode runs: each robot's models, the planner settings
    and the output folder, where earlier demo videos are replaced only with `overwrite`.
    `max_steps` shortens the episodes (None: the robot's limit)."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    out = check_output_folder(out, "demo folder")
    check_replaceable(sorted(p for robot in robots for p in out.glob(f"demo_{robot}_seed*")), "demo", overwrite)
    loaded = {robot: Models.load(Path(checkpoints) / robot, robot, "states") for robot in robots}
    for models in loaded.values():
        config.check(models.diffusion.diffusion.steps)
    rows = [
        "| robot | method | success | mean timesteps | collisions | out of bounds | timeouts |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    written: list[Path] = []
    videos: list[str] = []
    for robot, models in loaded.items():
        results = {
            method: evaluate(models, DEMO_SCENARIO, method, config, episodes, seed=seed, max_steps=max_steps)
            for method in DEMO_METHODS
        }
        for method, r in results.items():
            rows.append(
                f"| {robot} | {method} | {r['success_rate']:.2f} | {r['mean_timesteps']:.1f} | {r['collisions']} | "
                f"{r['out_of_bounds']} | {r['timeouts']} |"
            )
        shown = _showcase_seed(results)
        frames, outcome_projected, outcome_baseline = comparison(
            models, config, DEMO_SCENARIO, shown, max_steps=max_steps
        )
        fps = 1 / models.robot.control_timestep
        stem = out / f"demo_{robot}_seed{shown}"
        mp4 = write_video(stem.with_suffix(".mp4"), frames, fps)
        written.append(mp4)
        if gif:  # half size, for a README
            written.append(write_video(stem.with_suffix(".gif"), [f[::2, ::2] for f in frames], fps))
        videos.append(
            f"{mp4}: {robot}, seed {shown}: projection (left) {outcome_projected}, Diffuser (right) {outcome_baseline}"
        )
    return "\n".join(rows) + "\n", videos, written
