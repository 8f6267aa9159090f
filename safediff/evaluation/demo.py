"""`safediff demo`: the case for safe planning in two minutes, on the dynamic scenario.

For each robot the safest method (`feasible`), the paper's (`projection`) and the Diffuser
baseline run the same seeds, batched, in rounds of `episodes` seeds until a seed turns up on
which they end differently (at most `search` seeds). The video shows that seed, the three side by
side, drawn from the evaluated episodes themselves (their traces), captioned in every frame.
The seed shown is one on which the first method succeeds and most of the others fail (the earliest
of equals), else the first on which they differ at all, else the first seed; the line under the
table says which rule chose it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from envs.video import write_video
from safediff.models.checkpoint import Models
from safediff.evaluation.config import DEMO_SCENARIO, DemoConfig
from safediff.evaluation.episodes import EpisodeResult, method_config, run_episodes, summarise
from safediff.paths import check_output_folder, check_replaceable
from safediff.planning import METHOD_SUMMARIES, NEEDS_DYNAMICS, PlannerConfig
from safediff.evaluation.videos import side_by_side, trace_frames


@dataclass
class Showcase:
    """The seed a robot's video shows, and why."""

    seed: int
    outcomes: dict[str, str]  # method -> outcome on that seed
    reason: str  # said under the table


def showcase(results: dict[str, list[EpisodeResult]], methods: tuple[str, ...]) -> Showcase | None:
    """Of the seeds on which the first method succeeds, the one on which most of the others fail (the
    earliest of equals); else the first on which the methods end differently; None when they agree on
    every seed."""
    rows = [{m: r for m, r in zip(methods, episodes)} for episodes in zip(*(results[m] for m in methods))]
    failures = [sum(r.outcome != "success" for r in row.values()) for row in rows]
    best = [i for i, row in enumerate(rows) if row[methods[0]].outcome == "success" and failures[i]]
    differing = [i for i, row in enumerate(rows) if len({r.outcome for r in row.values()}) > 1]
    if best:
        index, reason = max(best, key=lambda i: (failures[i], -i)), f"{methods[0]} succeeds and most others fail"
    elif differing:
        index, reason = differing[0], "outcomes differ"
    else:
        return None
    row = rows[index]
    return Showcase(row[methods[0]].seed, {m: r.outcome for m, r in row.items()}, reason)


def demo(
    config: DemoConfig,
    out: Path,
    checkpoints: Path,
    planner: PlannerConfig = PlannerConfig(),
    overwrite=False,
    device: torch.device | str = "cpu",
):
    """A Markdown table of the results, a line per video saying what it shows, and the files written.

    Every input is checked before any episode runs: the settings, each robot's models and the output
    folder, where earlier demo videos are replaced only with `overwrite`. The planners plan on `device`."""
    config.check()
    out = check_output_folder(out, "demo folder")
    check_replaceable(sorted(p for robot in config.robots for p in out.glob(f"demo_{robot}_seed*")), "demo", overwrite)
    dynamics = any(m in NEEDS_DYNAMICS for m in config.methods)
    loaded = {
        robot: Models.load(Path(checkpoints) / robot, robot, "states", dynamics=dynamics).to(device)
        for robot in config.robots
    }
    for models in loaded.values():
        planner.check(models.diffusion.diffusion.steps)
    rows = [
        "| robot | method | what it is | success | mean timesteps | collisions | out of bounds | timeouts |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    written: list[Path] = []
    lines: list[str] = []
    for robot, models in loaded.items():
        results, chosen = _search(models, config, planner)
        limit = config.max_steps or models.robot.episode_steps
        for method in config.methods:
            s = summarise(results[method], limit)
            rows.append(
                f"| {robot} | {method} | {METHOD_SUMMARIES[method]} | {s['success_rate']:.2f} | "
                f"{s['mean_timesteps']:.1f} | {s['collisions']} | {s['out_of_bounds']} | {s['timeouts']} |"
            )
        seeds = f"seeds {config.seed}-{config.seed + len(results[config.methods[0]]) - 1}"
        if chosen is None:
            first = results[config.methods[0]][0]
            chosen = Showcase(first.seed, {m: results[m][0].outcome for m in config.methods}, "")
            why = f"no seed of {seeds} where the methods end differently; showing the first"
        else:
            why = f"the first of {seeds} where {chosen.reason}"
        episodes = {m: next(r for r in results[m] if r.seed == chosen.seed) for m in config.methods}
        panels = [
            trace_frames(robot, DEMO_SCENARIO, episodes[m], m, config.width, config.height, config.max_steps)
            for m in config.methods
        ]
        frames = side_by_side(*panels)
        fps = 1 / models.robot.control_timestep
        stem = out / f"demo_{robot}_seed{chosen.seed}"
        mp4 = write_video(stem.with_suffix(".mp4"), frames, fps)
        written.append(mp4)
        if config.gif:
            written.append(write_video(stem.with_suffix(".gif"), [f[::2, ::2] for f in frames], fps))
        said = ", ".join(f"{m} {o.replace('_', ' ')}" for m, o in chosen.outcomes.items())
        lines.append(f"{mp4}: {robot}, seed {chosen.seed} ({why}): {said}, left to right")
    return "\n".join(rows) + "\n", lines, written


def _search(models: Models, config: DemoConfig, planner: PlannerConfig):
    """Every method on rounds of seeds until a showcase seed is found or `search` seeds are spent; the
    traces of episodes not shown are dropped as each round ends."""
    results: dict[str, list[EpisodeResult]] = {m: [] for m in config.methods}
    first = config.seed
    chosen = None
    while chosen is None and first < config.seed + config.search:
        count = min(config.episodes, config.seed + config.search - first)
        round_results = {
            method: run_episodes(
                models,
                DEMO_SCENARIO,
                method_config(planner, method),
                count,
                seed=first,
                max_steps=config.max_steps,
                trace=True,
                description=f"{models.robot.name} {method} seeds {first}-{first + count - 1}",
            )
            for method in config.methods
        }
        chosen = showcase(round_results, config.methods)
        for method, episodes in round_results.items():
            keep = chosen.seed if chosen else config.seed
            for episode in episodes:
                if episode.seed != keep:
                    episode.trace = None
            results[method].extend(episodes)
        first += count
    return results, chosen
