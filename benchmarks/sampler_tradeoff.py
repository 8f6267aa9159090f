"""Success against latency of `feasible` under each sampler setting, on development seeds.

For every setting of `SETTINGS` and both robots: the dynamic scenario's success, collisions and
time-outs over `--episodes` episodes from seed `--seed` (development seeds, never the 0-99 the
results are tested on), and the median warm-started control step of one episode (B 16,
`planning_latency.control_step_parts`). Each (setting, robot) is written to its own JSON file
under `--out` and kept, so an interrupted run goes on where it stopped; the plot
`success_vs_latency.png` is drawn from the files there.

    OMP_NUM_THREADS=2 python benchmarks/sampler_tradeoff.py --out runs/sampler-tradeoff
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from planning_latency import control_step_parts
from safediff.evaluation.episodes import evaluate
from safediff.figures import pyplot, save
from safediff.models.checkpoint import Models
from safediff.paths import checkpoint_root
from safediff.planning import PlannerConfig
from safediff.planning.methods import with_method_sampler

# name -> `feasible`'s sampler settings, from the paper's sampler to the fewest passes
SETTINGS = {
    "ddpm K~3 (paper's sampler)": dict(sampler="ddpm"),
    "ddpm K~2": dict(sampler="ddpm", warm_start=2, unguided_last=1),
    "ddim 2 passes from level 2, eta 1": dict(sampler="ddim", ddim_steps=2, ddim_level=2, ddim_eta=1.0),
    "ddim 2 passes from level 3": dict(sampler="ddim", ddim_steps=2, ddim_level=3),
    "ddim 1 pass from level 2": dict(sampler="ddim", ddim_steps=1, ddim_level=2),
    "ddim 1 pass from level 1": dict(sampler="ddim", ddim_steps=1, ddim_level=1),
}
ROBOTS = ("point_mass", "quadrotor2d")


def measure(models: Models, config: PlannerConfig, episodes: int, seed: int, steps: int) -> dict:
    summary = evaluate(models, "dynamic", config, episodes, seed=seed, progress=True)
    latency, stages = control_step_parts(models, config, steps)
    return {
        "settings": summary["settings"],
        "episodes": episodes,
        "seed": seed,
        **{key: summary[key] for key in ("success_rate", "collisions", "timeouts", "out_of_bounds", "mean_timesteps")},
        "latency_ms": latency * 1e3,
        "stages_ms": {name: seconds * 1e3 for name, seconds in stages.items()},
    }


def plot(records: dict[str, dict[str, dict]], path: Path) -> Path:
    figure, axes = pyplot().subplots(1, len(ROBOTS), figsize=(6 * len(ROBOTS), 4.5))
    for axis, robot in zip(np.atleast_1d(axes), ROBOTS):
        for name, by_robot in records.items():
            if robot in by_robot:
                record = by_robot[robot]
                axis.scatter(record["latency_ms"], record["success_rate"])
                axis.annotate(name, (record["latency_ms"], record["success_rate"]), fontsize=7, xytext=(4, 2),
                              textcoords="offset points")
        axis.axvline(20, color="grey", linestyle=":", linewidth=1)
        axis.set(title=f"{robot}: feasible, dynamic", xlabel="median warm control step, ms (B 16)",
                 ylabel="success (development seeds)", ylim=(0, 1.05))
    return save(figure, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/sampler-tradeoff"))
    parser.add_argument("--checkpoints", type=Path, help="folder with one checkpoint folder per robot")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000, help="the first development seed")
    parser.add_argument("--steps", type=int, default=30, help="warm control steps the latency is the median of")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[str, dict]] = {}
    for robot in ROBOTS:
        models = Models.load(checkpoint_root(args.checkpoints) / robot, robot, "states", dynamics=True)
        for name in args.settings:
            path = args.out / f"{name.replace(' ', '_').replace('~', '')}-{robot}.json"
            if not path.exists():
                config = with_method_sampler(PlannerConfig(method="feasible").with_settings(**SETTINGS[name]))
                record = measure(models, config, args.episodes, args.seed, args.steps)
                path.write_text(json.dumps({"name": name, "robot": robot, **record}, indent=2) + "\n")
            record = json.loads(path.read_text())
            records.setdefault(name, {})[robot] = record
            print(
                f"{robot:12s} {name:36s} success {record['success_rate']:.2f} ({record['collisions']} collisions, "
                f"{record['timeouts']} time-outs), {record['latency_ms']:.1f} ms"
            )
    print(f"plot: {plot(records, args.out / 'success_vs_latency.png')}")


if __name__ == "__main__":
    main()
