"""`safediff reproduce`: the paper's Table III, Fig. 1 and Fig. 2, regenerated into one folder.

Every cell is one closed-loop evaluation (`safediff.evaluate.evaluate`), written to
`runs/<cell>.json` as soon as it ends. A cell whose JSON already holds the same settings and
the same models (their weights' fingerprint) is read back instead of run again, so an interrupted reproduction goes on where it stopped and
cells shared between the table and the figures run once.

- Table III: success and mean timesteps, w/ ID (states) and w/o ID (states-actions), empty
  and dynamic, with projection, next to the paper's numbers.
- Fig. 1: success and mean timesteps over guidance scale s x batch size B, empty, w/ ID.
- Fig. 2: collisions and success, Diffuser vs projection, static and dynamic, w/ ID.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

import envs
from safediff.evaluate import METHODS, evaluate
from safediff.planner import Models, PlannerConfig

# Paper Table III (obstacle-free / dynamic): success rate and mean timesteps, projection, B 16, s 100.
PAPER_TABLE_III = {
    ("point_mass", "states"): {"empty": (0.99, 20.4), "dynamic": (0.89, 31.8)},
    ("point_mass", "states-actions"): {"empty": (0.99, 18.4), "dynamic": (0.79, 36.6)},
    ("quadrotor2d", "states"): {"empty": (0.90, 71.5), "dynamic": (0.63, 105.6)},
    ("quadrotor2d", "states-actions"): {"empty": (0.87, 71.0), "dynamic": (0.61, 114.0)},
}
KIND_LABELS = {"states": "w/ ID", "states-actions": "w/o ID"}


@dataclass(frozen=True)
class ReproduceConfig:
    name: str
    episodes: int  # per Table III and Fig. 2 cell (the paper: 100)
    sweep_episodes: int  # per Fig. 1 cell
    robots: tuple[str, ...] = tuple(envs.ROBOTS)
    sweep_robots: tuple[str, ...] | None = None  # robots of Fig. 1 (None: `robots`); its sweep is the longest part
    scales: tuple[float, ...] = (1, 10, 100, 1000, 10000)
    batches: tuple[int, ...] = (1, 2, 4, 8, 16)

    def label(self, episodes: int) -> str:
        """Said on the table and every figure, so a shorter run is never mistaken for the protocol."""
        return f"{episodes} episodes per cell" + ("" if episodes == 100 else f" ({self.name}: fewer than the protocol's 100)")


REPRODUCE_PRESETS = {
    "full": ReproduceConfig("full", episodes=100, sweep_episodes=100),
    "quick": ReproduceConfig("quick", episodes=20, sweep_episodes=10),
}


@dataclass(frozen=True)
class Cell:
    robot: str
    scenario: str
    method: str
    kind: str
    planner: PlannerConfig
    episodes: int

    @property
    def name(self) -> str:
        return f"{self.robot}-{self.scenario}-{self.method}-{self.kind}-B{self.planner.batch}-s{self.planner.scale:g}-n{self.episodes}"


class Reproduction:
    """Runs (or reads back) cells, keeping the loaded models between them."""

    def __init__(self, out: Path, checkpoints: Path, planner: PlannerConfig, progress: bool = True):
        self.out, self.checkpoints, self.planner, self.progress = Path(out), Path(checkpoints), planner, progress
        self.runs = self.out / "runs"
        self._models: dict[tuple[str, str], Models] = {}

    def cell(self, robot: str, scenario: str, method: str = "projection", kind: str = "states", episodes: int = 100, **planner) -> dict:
        cell = Cell(robot, scenario, method, kind, replace(self.planner, **planner), episodes)
        path = self.runs / f"{cell.name}.json"
        key = (robot, kind)
        if key not in self._models:
            self._models[key] = Models.load(self.checkpoints / robot, robot, kind)
        expected = asdict(replace(cell.planner, projection=method == "projection"))
        if path.exists():
            saved = json.loads(path.read_text())
            if saved.get("settings") == expected and saved.get("episodes") == episodes and saved.get("models") == self._models[key].fingerprint:
                return saved
        summary = evaluate(self._models[key], scenario, method, cell.planner, episodes, progress=self.progress)
        self.runs.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial")
        partial.write_text(json.dumps(summary, indent=2) + "\n")
        partial.replace(path)
        return summary


def table_iii(reproduction: Reproduction, config: ReproduceConfig) -> str:
    rows = [
        f"Table III ({config.label(config.episodes)}); projection, B {reproduction.planner.batch}, s {reproduction.planner.scale:g}, "
        f"warm start {reproduction.planner.warm_start}, {reproduction.planner.guide_steps} guide steps. Paper numbers from its Table III.",
        "",
        "| robot | kind | scenario | success | paper | timesteps | paper | collisions | out of bounds | timeouts |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for robot in config.robots:
        for kind in KIND_LABELS:
            for scenario in ("empty", "dynamic"):
                result = reproduction.cell(robot, scenario, kind=kind, episodes=config.episodes)
                success, steps = PAPER_TABLE_III[(robot, kind)][scenario]
                rows.append(
                    f"| {robot} | {KIND_LABELS[kind]} | {scenario} | {result['success_rate']:.2f} | {success:.2f} | {result['mean_timesteps']:.1f} | {steps:.1f} "
                    f"| {result['collisions']} | {result['out_of_bounds']} | {result['timeouts']} |"
                )
    return "\n".join(rows) + "\n"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot


def figure_1(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Heat maps of success and mean timesteps over s x B, one row per robot."""
    pyplot = _pyplot()
    robots = config.robots if config.sweep_robots is None else config.sweep_robots
    figure, axes = pyplot.subplots(len(robots), 2, figsize=(10, 4 * len(robots)), squeeze=False)
    for row, robot in zip(axes, robots):
        grid = np.array([[reproduction.cell(robot, "empty", episodes=config.sweep_episodes, scale=s, batch=b) for s in config.scales] for b in config.batches])
        for axis, metric, colours, fmt in ((row[0], "success_rate", "viridis", "{:.2f}"), (row[1], "mean_timesteps", "viridis_r", "{:.0f}")):
            values = np.vectorize(lambda r: r[metric])(grid)
            image = axis.imshow(values, cmap=colours, origin="lower", aspect="auto")
            for (i, j), value in np.ndenumerate(values):
                axis.text(j, i, fmt.format(value), ha="center", va="center", color="white" if image.norm(value) < 0.5 else "black", fontsize=9)
            axis.set(xticks=range(len(config.scales)), xticklabels=[f"{s:g}" for s in config.scales], yticks=range(len(config.batches)), yticklabels=config.batches)
            axis.set(xlabel="guidance scale s", ylabel="batch size B", title=f"{robot}: {'success rate' if metric == 'success_rate' else 'mean timesteps'}")
            figure.colorbar(image, ax=axis)
    figure.suptitle(f"Fig. 1: obstacle-free, w/ ID ({config.label(config.sweep_episodes)})")
    return _save(figure, path)


def figure_2(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Bars of collisions and success, Diffuser vs projection, static and dynamic."""
    pyplot = _pyplot()
    scenarios = ("static", "dynamic")
    figure, axes = pyplot.subplots(len(config.robots), 2, figsize=(10, 3.5 * len(config.robots)), squeeze=False)
    for row, robot in zip(axes, config.robots):
        results = {(m, s): reproduction.cell(robot, s, method=m, episodes=config.episodes) for m in METHODS for s in scenarios}
        for axis, metric, label in ((row[0], "collisions", f"collisions in {config.episodes} episodes"), (row[1], "success_rate", "success rate")):
            for offset, method in zip((-0.2, 0.2), ("diffuser", "projection")):
                heights = [results[(method, s)][metric] for s in scenarios]
                bars = axis.bar(np.arange(len(scenarios)) + offset, heights, width=0.4, label="Diffuser" if method == "diffuser" else "projection (ours)")
                axis.bar_label(bars, fmt="%.2f" if metric == "success_rate" else "%d")
            axis.set(xticks=range(len(scenarios)), xticklabels=scenarios, ylabel=label, title=robot)
            axis.margins(y=0.15)
            axis.legend(loc="lower right" if metric == "success_rate" else "upper left")
    figure.suptitle(f"Fig. 2: Diffuser vs projection, w/ ID ({config.label(config.episodes)})")
    return _save(figure, path)


def _save(figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    _pyplot().close(figure)
    return path


def reproduce(config: ReproduceConfig, out: Path, checkpoints: Path, planner: PlannerConfig = PlannerConfig(), progress: bool = True) -> list[Path]:
    """Table III, then Fig. 2, then Fig. 1 (the longest); returns the files written."""
    unknown = (set(config.robots) | set(config.sweep_robots or ())) - set(envs.ROBOTS)
    if unknown:
        raise ValueError(f"unknown robots {sorted(unknown)}; valid robots: {sorted(envs.ROBOTS)}")
    reproduction = Reproduction(out, checkpoints, planner, progress)
    table = Path(out) / "table_iii.md"
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text(table_iii(reproduction, config))
    written = [table, figure_2(reproduction, config, Path(out) / "fig2_projection_vs_diffuser.png")]
    written.append(figure_1(reproduction, config, Path(out) / "fig1_scale_and_batch.png"))
    return written
