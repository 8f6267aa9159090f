"""Success against latency of `feasible` under each sampler setting, on development seeds.

For each robot (`--robots`, both by default) and every setting of `SETTINGS`:
- success, collisions and time-outs in the dynamic scenario over `--episodes` episodes from seed
  `--seed` (development seeds, never the 0-99 the results are tested on), written as
  `safediff evaluate` writes its summary, to `<out>/<setting>-<robot>.json`, and kept: a rerun
  evaluates only what is missing;
- the median warm-started control step of one episode (B 16), every setting's planner taking one
  step in turn, so that the machine's drift falls on all of them alike (`latency-<robot>.json`,
  measured again on every run);
then the plot `success_vs_latency.png` and a markdown table of both.

    OMP_NUM_THREADS=2 python benchmarks/sampler_tradeoff.py --out runs/sampler-tradeoff
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path


from planning_latency import control_step_parts
from safediff.evaluation.episodes import evaluate
from safediff.figures import pyplot, save
from safediff.models.checkpoint import Models
from safediff.paths import checkpoint_root
from safediff.planning import PlannerConfig
from safediff.evaluation.records import recorded_settings


def ddim(passes: int, level: int, guided: int, **more) -> dict:
    """DDIM's settings: `passes` from `level`, the first `guided` of them guided."""
    return dict(sampler="ddim", ddim_steps=passes, ddim_level=level, ddim_unguided_last=passes - guided, **more)


# name -> `feasible`'s sampler settings; (U-Net passes, value gradients) of a warm step in the name
SETTINGS = {
    "ddpm K~3 (3, 1): the paper's": dict(sampler="ddpm"),
    "ddpm K~2 (2, 1)": dict(sampler="ddpm", warm_start=2, unguided_last=1),
    "ddim from 3 (2, 2)": ddim(2, 3, 2),
    "ddim from 3 (2, 1): feasible's, no distilled model": ddim(2, 3, 1),
    "ddim from 2, eta 1 (2, 2)": ddim(2, 2, 2, ddim_eta=1.0),
    "ddim from 2, eta 1 (2, 1)": ddim(2, 2, 1, ddim_eta=1.0),
    "ddim from 3 (1, 1)": ddim(1, 3, 1),
    "ddim from 2 (1, 1)": ddim(1, 2, 1),
    "ddim from 1 (1, 1)": ddim(1, 1, 1),
    "ddim from 2, input guided (1, 1)": ddim(1, 2, 1, ddim_guide="input"),
    "ddim from 2, s 200 (1, 1)": ddim(1, 2, 1, scale=200.0),
    "distilled from 3 (1, 0): feasible's": dict(sampler="distilled"),
}
ROBOTS = ("point_mass", "quadrotor2d")


def config_of(name: str) -> PlannerConfig:
    return PlannerConfig(method="feasible").with_settings(**SETTINGS[name])  # each names its sampler


def slug(name: str) -> str:
    """The setting's name in file names: ddim-from-3-2-2."""
    return re.sub(r"[^a-z0-9]+", "-", name.split(":")[0].lower().replace("~", "")).strip("-")


def check_kept(path: Path, config: PlannerConfig, args: argparse.Namespace) -> None:
    """Refuse a kept summary of other settings, episodes or seeds than asked (it would be plotted as these)."""
    summary = json.loads(path.read_text())
    expected = recorded_settings(config)
    other = {k: v for k, v in summary["settings"].items() if expected.get(k, v) != v}
    if other or (len(summary["per_episode"]), summary["seed"]) != (args.episodes, args.seed):
        raise SystemExit(
            f"{path} holds {len(summary['per_episode'])} episodes from seed {summary['seed']} with settings {other}, "
            f"not {args.episodes} from {args.seed} with {[expected.get(k) for k in other]}: delete it to evaluate again"
        )


def plot(points: dict[str, dict[str, tuple[float, float]]], path: Path) -> Path:
    """Success against latency, one panel per robot, one marker per setting (named in the legend)."""
    figure, axes = pyplot().subplots(1, len(points), figsize=(6 * len(points), 4.5), squeeze=False)
    markers = "os^vD<>pXP*h"
    for axis, robot in zip(axes[0], points):
        for i, (name, (latency, success)) in enumerate(points[robot].items()):
            axis.scatter(latency, success, marker=markers[i % len(markers)], color=f"C{i % 10}", s=60, label=name)
        axis.axvline(20, color="grey", linestyle=":", linewidth=1)
        axis.set(
            title=f"{robot}: feasible, dynamic scenario",
            xlabel="median warm-started control step, ms (B 16)",
            ylabel="success on development seeds",
            ylim=(0, 1.05),
        )
    # below every point: the settings' success on development seeds is over 0.5 on both robots
    axes[0][0].legend(loc="lower left", fontsize=7, title="sampler (U-Net passes, value gradients)", title_fontsize=8)
    return save(figure, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/sampler-tradeoff"))
    parser.add_argument("--checkpoints", type=Path, help="folder with one checkpoint folder per robot")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000, help="the first development seed")
    parser.add_argument("--steps", type=int, default=30, help="warm control steps each latency is the median of")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, default=list(ROBOTS))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    points: dict[str, dict[str, tuple[float, float]]] = {}
    rows = [
        "| setting (U-Net passes, value gradients) | robot | success | collisions | time-outs | mean steps | step ms |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for robot in args.robots:
        models = Models.load(checkpoint_root(args.checkpoints) / robot, robot, "states", dynamics=True)
        for name in args.settings:
            path = args.out / f"{slug(name)}-{robot}.json"
            if not path.exists():
                summary = evaluate(models, "dynamic", config_of(name), args.episodes, seed=args.seed)
                path.write_text(json.dumps(summary, indent=2) + "\n")
            check_kept(path, config_of(name), args)
        measured = control_step_parts(models, [config_of(name) for name in args.settings], args.steps)
        latency = {
            name: {"step_ms": step * 1e3, "stages_ms": {stage: seconds * 1e3 for stage, seconds in stages.items()}}
            for name, (step, stages) in zip(args.settings, measured)
        }
        (args.out / f"latency-{robot}.json").write_text(json.dumps(latency, indent=2) + "\n")
        points[robot] = {}
        for name in args.settings:
            summary = json.loads((args.out / f"{slug(name)}-{robot}.json").read_text())
            step = latency[name]["step_ms"]
            points[robot][name] = (step, summary["success_rate"])
            rows.append(
                f"| {name} | {robot} | {summary['success_rate']:.2f} | {summary['collisions']} | "
                f"{summary['timeouts']} | {summary['mean_timesteps']:.1f} | {step:.1f} |"
            )
    print("\n".join(rows))
    (args.out / "table.md").write_text("\n".join(rows) + "\n")
    print(f"plot: {plot(points, args.out / 'success_vs_latency.png')}")


if __name__ == "__main__":
    main()
