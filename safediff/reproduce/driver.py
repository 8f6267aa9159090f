"""`safediff reproduce`: the paper's Table III, Fig. 1 and Fig. 2, regenerated into one folder.

Every cell is one closed-loop evaluation (`safediff.evaluation.episodes.evaluate`), written to
`runs/<cell>.json` as soon as it ends. A cell's file name ends in a hash of everything that
changes its numbers (robot, scenario, method, trajectory kind, episodes, seed, episode limit, every
planner setting, the models' weights), and the file holds those settings under `key`: a cell
already on disk is read back instead of run again, so an interrupted reproduction goes on
where it stopped, cells shared between the table and the figures run once, and a run with
other settings adds its own cells beside the others. A damaged cell file is moved aside
(`.damaged`) with a warning that names it, and the cell runs again. Two runs into one folder at
the same time share the cells out between them (a claim per cell, `Reproduction`), and every
file they both write (tables, figures, videos, `index.html`, `reproduce.json`) is replaced
atomically, so neither reads or leaves half of one.

`reproduce.json` records the settings the table and figures were made with; a folder whose
table and figures came from other settings is not written into without `overwrite`. `check`
(`safediff reproduce --check`) says, running and writing nothing, which cells a run into a
folder would evaluate and which of its tables it would change.

- Table III: success and mean timesteps, w/ ID (states) and w/o ID (states-actions), empty
  and dynamic, with projection, next to the paper's numbers.
- Fig. 1: success and mean timesteps over guidance scale s x batch size B, empty, w/ ID.
- Fig. 2: collisions and success, Diffuser vs projection, static and dynamic, w/ ID.
- Rollouts: one video per robot and method (the first episode of its dynamic cell), and
  `index.html`, the page that shows everything (`safediff.reproduce.report`).
- Safety: every method (the Diffuser baseline, the paper's projection, SafeDiffuser's barrier,
  the feasible projection, MPPI on the learned forward model, and the oracle MPC on the true
  dynamics) on both robots, static and dynamic, w/ ID: success, collisions, timesteps,
  tracking error, clearance over every physics substep, fallback steps and latency.

Every success rate is given with its 95 % Wilson interval, so a reader sees which differences
are larger than the sampling error of the episodes.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

import envs
from envs.files import write_atomically
from envs.video import write_video
from safediff import figures
from safediff.reproduce import report
from safediff.reproduce.cells import recorded_settings, settings_key
from safediff.reproduce.claims import Claim
from safediff.reproduce.paper import PAPER_ROBOTS, PAPER_TABLE_III
from safediff.evaluation.episodes import evaluate
from safediff.paths import check_output_folder
from safediff.models.checkpoint import Models
from safediff.planning import METHODS, MPC_METHODS, NEEDS_DYNAMICS, PlannerConfig
from safediff.evaluation.videos import record

TRAJECTORY_LABELS = {"states": "w/ ID", "states-actions": "w/o ID"}
SAFETY_METHODS = tuple(METHODS)  # the package's methods, in the registry's order: baselines first
SELECTION_LABELS = {
    "value": "the safe plan of highest value (the paper's selection)",
    "unmoved": "selection unmoved: of the safe plans, those the projection left in place (ours)",
}
FIGURE_2_METHODS = ("diffuser", "projection")
FIGURE_2_SCENARIOS = ("static", "dynamic")


def wilson(successes: int, episodes: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate: sound at 0 and 1 and for few episodes."""
    rate = successes / episodes
    centre = (rate + z**2 / (2 * episodes)) / (1 + z**2 / episodes)
    half = z / (1 + z**2 / episodes) * np.sqrt(rate * (1 - rate) / episodes + z**2 / (4 * episodes**2))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def success_interval(result: dict) -> tuple[float, float]:
    """The Wilson interval of a cell's success rate."""
    return wilson(round(result["success_rate"] * result["episodes"]), result["episodes"])


def success_with_interval(result: dict) -> str:
    low, high = success_interval(result)
    return f"{result['success_rate']:.2f} [{low:.2f}, {high:.2f}]"


@dataclass(frozen=True)
class ReproduceConfig:
    name: str
    episodes: int  # per Table III and Fig. 2 cell (the paper: 100)
    sweep_episodes: int  # per Fig. 1 cell
    robots: tuple[str, ...] = PAPER_ROBOTS  # any registered robot; one without paper numbers gets rows without them
    trajectories: tuple[str, ...] = tuple(TRAJECTORY_LABELS)  # trajectory kinds of Table III
    sweep_robots: tuple[str, ...] | None = (
        None  # robots of Fig. 1 (None: `robots`; empty: no Fig. 1); its sweep is the longest part
    )
    scales: tuple[float, ...] = (1, 10, 100, 1000, 10000)
    batches: tuple[int, ...] = (1, 2, 4, 8, 16)
    max_steps: int | None = None  # shorter episodes than the protocol's (tests); None: the robot's limit
    safety_methods: tuple[str, ...] = SAFETY_METHODS  # columns of the safety table
    videos: bool = True  # one rollout video per robot and method in the report (index.html)
    selections: tuple[str, ...] = ("unmoved",)  # a further Table III for each, beside the paper's selection

    def label(self, episodes: int) -> str:
        """Said on the table and every figure, so a shorter run is never mistaken for the protocol."""
        return f"{episodes} episodes per cell" + (
            "" if episodes == 100 else f" ({self.name}: fewer than the protocol's 100)"
        )


REPRODUCE_PRESETS = {
    "full": ReproduceConfig("full", episodes=100, sweep_episodes=100),
    "quick": ReproduceConfig("quick", episodes=20, sweep_episodes=10),
}


@dataclass(frozen=True)
class Cell:
    robot: str
    scenario: str
    method: str
    trajectory: str  # stored under the key "kind", the name the committed cells were written with
    planner: PlannerConfig  # with `projection` set by the method
    episodes: int
    episode_limit: int
    models: str  # fingerprint of the weights

    def key(self) -> dict:
        """Everything that changes the cell's numbers; stored in its file, hashed into its name."""
        fields = {k: v for k, v in asdict(self).items() if k not in ("planner", "trajectory")}
        return {**fields, "kind": self.trajectory, "seed": 0, "settings": settings_key(self.planner)}

    @property
    def name(self) -> str:
        digest = hashlib.sha256(json.dumps(self.key(), sort_keys=True).encode()).hexdigest()[:10]
        planner = f"B{self.planner.batch}-s{self.planner.scale:g}"
        return f"{self.robot}-{self.scenario}-{self.method}-{self.trajectory}-{planner}-n{self.episodes}-{digest}"


@dataclass(frozen=True)
class Request:
    """A cell a table or figure reads: what to evaluate, before models and settings are resolved."""

    robot: str
    scenario: str
    method: str = "projection"
    trajectory: str = "states"
    episodes: int = 100
    planner: tuple[tuple[str, float | str], ...] = ()  # planner settings that differ from the run's


class Reproduction:
    """Runs (or reads back) cells with models loaded once, all before the first cell runs.

    Locally a cell runs when a table first asks for it. With `ray` (an address, or
    `safediff.reproduce.cluster.LOCAL`) `run_missing` first sends every missing cell out as a Ray task and
    writes each one's file as it returns; the tables then read them back.

    Runs into one folder at the same time share its cells: a process claims a cell
    (`<cell>.json.claim`, `safediff.reproduce.claims`) before it evaluates it, and a cell another process
    holds is passed over for the next, then waited for; a claim left by a process that ended
    is taken over with a warning. Every cell is evaluated once, and its file is a lone run's."""

    def __init__(
        self,
        out: Path,
        planner: PlannerConfig,
        models: dict[tuple[str, str], Models],
        max_steps: int | None = None,
        progress: bool = True,
    ):
        self.runs, self.planner, self.models, self.max_steps, self.progress = (
            Path(out) / "runs",
            planner,
            models,
            max_steps,
            progress,
        )

    def resolve(self, request: Request) -> tuple[Cell, Models]:
        """The cell's full key and the models it runs with."""
        models = self.models[(request.robot, request.trajectory)]
        if request.method not in NEEDS_DYNAMICS:  # the cell names the weights its method uses, and only those
            models = replace(models, dynamics=None)
        weights = (
            models.fingerprint_of("dynamics") if request.method in MPC_METHODS else models.fingerprint
        )  # the MPC reads only the horizon of the others
        settings = replace(self.planner, **dict(request.planner), method=request.method)
        cell = Cell(
            request.robot,
            request.scenario,
            request.method,
            request.trajectory,
            settings,
            request.episodes,
            self.max_steps or models.robot.episode_steps,
            weights,
        )
        return cell, models

    def cell(self, request: Request) -> dict:
        """The cell's summary: read back from its file, else evaluated here and written."""
        return self.cells([request])[0]

    def cells(self, requests: list[Request]) -> list[dict]:
        """The cells' summaries, each read back or evaluated here, in order; a cell that another
        process is evaluating (it holds the cell's claim) is passed over for the others, then
        waited for and read back, or taken over should that process end without writing it."""
        jobs = [self.resolve(request) for request in requests]
        resolved = {cell.name: (cell, models) for cell, models in jobs}
        done = {name: summary for name, job in resolved.items() if (summary := self._read_or_run(*job)) is not None}
        waiting = {name: job for name, job in resolved.items() if name not in done}
        if waiting:
            done |= self._wait_for(waiting)
        return [done[cell.name] for cell, _ in jobs]

    def missing(self, requests: list[Request]) -> dict[str, str]:
        """The cells of `requests` that `cells` would run, by name, each with why; none is run."""
        found = {}
        for cell, _ in map(self.resolve, requests):
            saved, problem = self._load(self._path(cell), cell.key())
            if saved is None:
                found[cell.name] = problem or "no file"
        return found

    def run_missing(self, requests: list[Request], ray: str) -> None:
        """Every cell of `requests` not yet on disk, as Ray tasks on `ray`: each claimed before it
        is sent out (a cell another process holds is left to it: the tables wait for it), its
        claim released when its file is written or the run stops."""
        from safediff.reproduce import cluster

        claimed: dict[str, tuple[Claim, Cell, Models]] = {}
        try:
            for cell, models in map(self.resolve, requests):
                if cell.name not in claimed:
                    _, claim = self._claim(cell)
                    if claim is not None:
                        claimed[cell.name] = (claim, cell, models)
            sent = list(claimed.values())
            jobs = [self._job(cell, models) for _, cell, models in sent]
            for index, summary in cluster.run_tasks(_evaluate_cell, jobs, ray, "reproduce cells", self.progress):
                claim, cell, _ = sent[index]
                self._write(self._path(cell), cell, summary)
                claim.release()
        finally:
            for claim, _, _ in claimed.values():
                claim.release()

    def _path(self, cell: Cell) -> Path:
        return self.runs / f"{cell.name}.json"

    def _claim(self, cell: Cell) -> tuple[dict | None, Claim | None]:
        """(the cell read back, None), or (None, this process's claim on it), or (None, None) while
        another process holds it."""
        path = self._path(cell)
        saved, _ = self._load(path, cell.key())  # without a claim: a read-only folder's cells are read too
        if saved is not None:
            return saved, None
        self.runs.mkdir(parents=True, exist_ok=True)
        claim = Claim.take(path)
        if claim is None:
            return None, None
        saved = self._read(path, cell.key())  # written just before the claim was taken, or damaged: moved aside
        if saved is not None:
            claim.release()
            return saved, None
        return None, claim

    def _read_or_run(self, cell: Cell, models: Models) -> dict | None:
        """The cell read back, or evaluated here and written; None while another process holds it."""
        saved, claim = self._claim(cell)
        if claim is None:
            return saved
        try:
            return self._write(self._path(cell), cell, _evaluate_cell(*self._job(cell, models), progress=self.progress))
        finally:
            claim.release()

    def _wait_for(self, waiting: dict[str, tuple[Cell, Models]], poll_seconds: float = 0.5) -> dict[str, dict]:
        """The cells other processes hold, as each appears (or is taken over)."""
        if self.progress:
            holders = "; ".join(f"{name} ({Claim.holder(self._path(cell))})" for name, (cell, _) in waiting.items())
            tqdm.write(f"waiting for {len(waiting)} cell(s) that another process is evaluating: {holders}")
        done: dict[str, dict] = {}
        with tqdm(total=len(waiting), desc="cells of another process", unit="cell", disable=not self.progress) as bar:
            while len(done) < len(waiting):
                time.sleep(poll_seconds)
                for name, job in waiting.items():
                    if name not in done and (summary := self._read_or_run(*job)) is not None:
                        done[name] = summary
                        bar.update()
        return done

    def _job(self, cell: Cell, models: Models) -> tuple:
        return models, cell.scenario, cell.planner, cell.episodes, self.max_steps

    @staticmethod
    def _write(path: Path, cell: Cell, summary: dict) -> dict:
        entry = {"key": cell.key(), **summary}
        write_atomically(path, lambda partial: partial.write_text(json.dumps(entry, indent=2) + "\n"))
        return summary

    @staticmethod
    def _load(path: Path, key: dict) -> tuple[dict | None, str | None]:
        """(the finished cell at `path`, None), or (None, what is wrong with its file), or (None, None)."""
        if not path.exists():
            return None, None
        try:
            saved = json.loads(path.read_text())
            if saved.get("key") == key:
                return saved, None
            return None, "it holds the results of other settings"
        except (ValueError, UnicodeDecodeError, AttributeError) as error:
            return None, f"it cannot be read ({error})"

    @classmethod
    def _read(cls, path: Path, key: dict) -> dict | None:
        """The finished cell at `path`, or None; a damaged file (or one of other settings) is moved
        aside. Only with the cell's claim: the file is not moved from under another process."""
        saved, problem = cls._load(path, key)
        if problem is not None:
            aside = path.with_name(f"{path.name}.damaged")
            path.replace(aside)
            warnings.warn(f"cell file {path}: {problem}; moved to {aside}, running the cell again", stacklevel=2)
        return saved


def _evaluate_cell(
    models: Models,
    scenario: str,
    planner: PlannerConfig,
    episodes: int,
    max_steps: int | None,
    progress: bool = False,
) -> dict:
    """One cell (its method is the planner's), run here or as a Ray task: the same call either way."""
    return evaluate(models, scenario, planner, episodes, max_steps=max_steps, progress=progress)


def table_iii_requests(config: ReproduceConfig, selection: str = "value") -> list[Request]:
    return [
        Request(robot, scenario, trajectory=kind, episodes=config.episodes, planner=(("selection", selection),))
        for robot in config.robots
        for kind in config.trajectories
        for scenario in ("empty", "dynamic")
    ]


def table_iii(reproduction: Reproduction, config: ReproduceConfig, selection: str = "value") -> str:
    """One row per robot, trajectory kind and scenario; the paper's numbers beside ours where the
    paper has the robot. `selection` "value" is the paper's planner; "unmoved" ours (PlannerConfig)."""
    rows_in_paper = [(robot, kind) in PAPER_TABLE_III for robot in config.robots for kind in config.trajectories]
    with_paper, all_in_paper = any(rows_in_paper), all(rows_in_paper)
    paper = " paper |" if with_paper else ""
    rows = [
        f"Table III ({config.label(config.episodes)}); projection, B {reproduction.planner.batch}, s "
        f"{reproduction.planner.scale:g}, "
        f"warm start {reproduction.planner.warm_start}, {reproduction.planner.guide_steps} guide steps, "
        + SELECTION_LABELS[selection]
        + "."
        + (" Paper numbers from its Table III." if with_paper else "")
        + (" -: the paper has no such robot or kind." if with_paper and not all_in_paper else ""),
        "",
        "Success rates with their 95 % Wilson interval.",
        "",
        f"| robot | kind | scenario | success [95 % CI] |{paper} timesteps |{paper} collisions | out of bounds | "
        "timeouts |",
        "|" + " --- |" * (8 + 2 * with_paper),
    ]
    requests = table_iii_requests(config, selection)
    for request, result in zip(requests, reproduction.cells(requests)):
        reference = PAPER_TABLE_III.get((request.robot, request.trajectory), {}).get(request.scenario)
        success, steps = (f" {reference[0]:.2f} |", f" {reference[1]:.1f} |") if reference else (" - |", " - |")
        rows.append(
            f"| {request.robot} | {TRAJECTORY_LABELS[request.trajectory]} | {request.scenario} | "
            f"{success_with_interval(result)} |{success if with_paper else ''} {result['mean_timesteps']:.1f} |"
            f"{steps if with_paper else ''} {result['collisions']} | {result['out_of_bounds']} | {result['timeouts']} |"
        )
    return "\n".join(rows) + "\n"


def safety_requests(config: ReproduceConfig) -> list[Request]:
    """Every method, then the projection with each further selection (when the table has it)."""
    selections = config.selections if "projection" in config.safety_methods else ()
    return [
        request
        for robot in config.robots
        for scenario in ("static", "dynamic")
        for request in (
            *(Request(robot, scenario, method=method, episodes=config.episodes) for method in config.safety_methods),
            *(
                Request(robot, scenario, episodes=config.episodes, planner=(("selection", selection),))
                for selection in selections
            ),
        )
    ]


def _method_label(request: Request) -> str:
    selection = dict(request.planner).get("selection", "value")
    return request.method if selection == "value" else f"{request.method}, {selection}"


def safety_table(reproduction: Reproduction, config: ReproduceConfig) -> str:
    """Every method on both robots, static and dynamic, w/ ID: the safety the robot really gets."""
    rows = [
        f"Safety ({config.label(config.episodes)}), w/ ID, B {reproduction.planner.batch}, s "
        f"{reproduction.planner.scale:g}. Success rates with their 95 % Wilson interval;",
        "clearance: the smallest distance of the robot's body to an obstacle over every physics substep of every "
        "episode (negative: contact);",
        "tracking: the median distance between the position reached and the chosen plan's next one; fallback: control "
        "steps at which no plan was safe;",
        "latency: the median wall time of one planning call, which plans all running episodes together (the "
        "evaluation's batching; per-episode latency is in benchmarks/planning_latency.py);",
        "-: the cell was evaluated before that metric was recorded.",
        "",
        "| robot | scenario | method | success [95 % CI] | collisions | out of bounds | timeouts | timesteps | "
        "clearance m | tracking mm | fallback steps | latency ms |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    requests = safety_requests(config)
    for request, r in zip(requests, reproduction.cells(requests)):
        # A cell evaluated before a metric existed lacks it: shown as "-", never invented.
        clearance = "-" if r.get("min_clearance_substeps") is None else f"{r['min_clearance_substeps']:.3f}"
        tracking = "-" if "tracking_error_m" not in r else f"{r['tracking_error_m']['median'] * 1e3:.1f}"
        rows.append(
            f"| {request.robot} | {request.scenario} | {_method_label(request)} | {success_with_interval(r)} | "
            f"{r['collisions']} | {r['out_of_bounds']} | {r['timeouts']} | {r['mean_timesteps']:.1f} "
            f"| {clearance} | {tracking} | {r.get('fallback_steps', '-')} | {r['latency_ms']['median']:.0f} |"
        )
    return "\n".join(rows) + "\n"


def sweep_robots(config: ReproduceConfig) -> tuple[str, ...]:
    return config.robots if config.sweep_robots is None else config.sweep_robots


def figure_1_requests(config: ReproduceConfig, robot: str) -> list[Request]:
    """The s x B grid of one robot, batch-major (a row per batch size)."""
    return [
        Request(robot, "empty", episodes=config.sweep_episodes, planner=(("scale", s), ("batch", b)))
        for b in config.batches
        for s in config.scales
    ]


def figure_1(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Heat maps of success and mean timesteps over s x B, one row per robot; each success rate
    with its 95 % Wilson interval below it (a heat map's error bar: few episodes per cell)."""
    pyplot = figures.pyplot()
    robots = sweep_robots(config)
    figure, axes = pyplot.subplots(len(robots), 2, figsize=(10, 4 * len(robots)), squeeze=False)
    for row, robot in zip(axes, robots):
        cells = reproduction.cells(figure_1_requests(config, robot))
        shape = (len(config.batches), len(config.scales))
        for axis, metric, colours, fmt in (
            (row[0], "success_rate", "viridis", "{:.2f}"),
            (row[1], "mean_timesteps", "viridis_r", "{:.0f}"),
        ):
            values = np.array([cell[metric] for cell in cells]).reshape(shape)
            image = axis.imshow(values, cmap=colours, origin="lower", aspect="auto")
            for (i, j), value in np.ndenumerate(values):
                lines = [(fmt.format(value), 0.0, 9)]  # text, height above the cell's centre, font size
                if metric == "success_rate":
                    interval = "[{:.2f}, {:.2f}]".format(*success_interval(cells[i * shape[1] + j]))
                    lines = [(lines[0][0], 0.14, 9), (interval, -0.18, 7)]
                for text, lift, size in lines:
                    axis.text(
                        j,
                        i + lift,
                        text,
                        ha="center",
                        va="center",
                        color="white" if image.norm(value) < 0.5 else "black",
                        fontsize=size,
                    )
            axis.set(
                xticks=range(len(config.scales)),
                xticklabels=[f"{s:g}" for s in config.scales],
                yticks=range(len(config.batches)),
                yticklabels=config.batches,
            )
            axis.set(
                xlabel="guidance scale s",
                ylabel="batch size B",
                title=f"{robot}: {'success rate [95 % CI]' if metric == 'success_rate' else 'mean timesteps'}",
            )
            figure.colorbar(image, ax=axis)
    figure.suptitle(f"Fig. 1: obstacle-free, w/ ID ({config.label(config.sweep_episodes)})")
    return figures.save(figure, path)


def figure_2_requests(config: ReproduceConfig, robot: str) -> list[Request]:
    return [
        Request(robot, scenario, method=method, episodes=config.episodes)
        for method in FIGURE_2_METHODS
        for scenario in FIGURE_2_SCENARIOS
    ]


def figure_2(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Bars of collisions and success, Diffuser vs projection, static and dynamic; the success
    rates with their 95 % Wilson intervals as error bars, as the tables give them."""
    pyplot = figures.pyplot()
    scenarios = FIGURE_2_SCENARIOS
    figure, axes = pyplot.subplots(len(config.robots), 2, figsize=(10, 3.5 * len(config.robots)), squeeze=False)
    for row, robot in zip(axes, config.robots):
        requests = figure_2_requests(config, robot)
        results = {(r.method, r.scenario): cell for r, cell in zip(requests, reproduction.cells(requests))}
        for axis, metric, label in (
            (row[0], "collisions", f"collisions in {config.episodes} episodes"),
            (row[1], "success_rate", "success rate [95 % CI]"),
        ):
            for offset, method in zip((-0.2, 0.2), FIGURE_2_METHODS):
                cells = [results[(method, s)] for s in scenarios]
                heights = np.array([cell[metric] for cell in cells])
                errors = None
                if metric == "success_rate":
                    low, high = np.array([success_interval(cell) for cell in cells]).T
                    errors = [heights - low, high - heights]
                bars = axis.bar(
                    np.arange(len(scenarios)) + offset,
                    heights,
                    width=0.4,
                    yerr=errors,
                    capsize=4,
                    label="Diffuser" if method == "diffuser" else "projection (ours)",
                )
                axis.bar_label(bars, fmt="%.2f" if metric == "success_rate" else "%d")
            axis.set(xticks=range(len(scenarios)), xticklabels=scenarios, ylabel=label, title=robot)
            axis.margins(y=0.15)
            axis.legend(loc="lower right" if metric == "success_rate" else "upper left")
    figure.suptitle(f"Fig. 2: Diffuser vs projection, w/ ID ({config.label(config.episodes)})")
    return figures.save(figure, path)


def _manifest(config: ReproduceConfig, planner: PlannerConfig, models: dict[tuple[str, str], Models]) -> dict:
    manifest = {
        # What changes the numbers of the files there: videos and further Table IIIs only add files.
        "reproduce": {k: v for k, v in asdict(config).items() if k not in ("videos", "selections")},
        "planner": recorded_settings(planner),
        "models": {f"{robot} {kind}": m.fingerprint for (robot, kind), m in sorted(models.items())},
    }
    return json.loads(json.dumps(manifest))  # as it reads back from its file


def _manifest_text(manifest: dict) -> str:
    return json.dumps(manifest, indent=2) + "\n"


def _write_text(path: Path, text: str) -> None:
    """Atomically: another run into the folder (or index.html, which copies the tables) never reads half of it."""
    write_atomically(path, lambda partial: partial.write_text(text))


SAFETY_TABLE = "safety.md"


def _tables(config: ReproduceConfig) -> dict[str, tuple[str, Callable[[Reproduction], str]]]:
    """Every table of a reproduction: its file name, its title in index.html and what renders it."""
    return {
        "table_iii.md": ("Table III", partial(table_iii, config=config)),
        **{
            f"table_iii_{s}.md": (f"Table III, selection {s} (ours)", partial(table_iii, config=config, selection=s))
            for s in config.selections
        },
        **(
            {SAFETY_TABLE: ("Safety: every method", partial(safety_table, config=config))}
            if config.safety_methods
            else {}
        ),
    }


def _prepare(config: ReproduceConfig, checkpoints: Path, planner: PlannerConfig) -> dict[tuple[str, str], Models]:
    """The models of every cell, with the robots, trajectory kinds, selections, methods and planner
    settings checked: everything that can be wrong, before any work."""
    robots_of_sweep = sweep_robots(config)
    for robot in {*config.robots, *robots_of_sweep}:
        envs.robot_spec(robot)  # a clear error for an unknown robot, before any work
    unknown_kinds = set(config.trajectories) - set(TRAJECTORY_LABELS)
    if unknown_kinds or not config.trajectories:
        raise ValueError(
            f"Table III's trajectory kinds must be some of {list(TRAJECTORY_LABELS)}, got {list(config.trajectories)}"
        )
    if any(s not in SELECTION_LABELS or s == "value" for s in config.selections):
        raise ValueError(
            f"further selections must be some of {[s for s in SELECTION_LABELS if s != 'value']} (table_iii.md has "
            f"the paper's), got {list(config.selections)}"
        )
    unknown_methods = set(config.safety_methods) - set(METHODS)
    if unknown_methods:
        raise ValueError(f"unknown methods {sorted(unknown_methods)}; valid methods: {list(METHODS)}")
    needed = sorted(
        {(robot, kind) for robot in config.robots for kind in config.trajectories}
        | {(robot, "states") for robot in config.robots}
        | {(robot, "states") for robot in robots_of_sweep}
    )
    dynamics = bool(set(config.safety_methods) & set(NEEDS_DYNAMICS))
    models = {
        (robot, kind): Models.load(Path(checkpoints) / robot, robot, kind, dynamics=dynamics and kind == "states")
        for robot, kind in needed
    }
    for loaded in models.values():
        planner.check(loaded.diffusion.diffusion.steps)
    return models


def reproduce(
    config: ReproduceConfig,
    out: Path,
    checkpoints: Path,
    planner: PlannerConfig = PlannerConfig(),
    progress: bool = True,
    overwrite: bool = False,
    ray: str | None = None,
) -> list[Path]:
    """Table III, then Fig. 2, the safety table, then Fig. 1 (the longest); returns the files written.

    Everything is checked before the first cell runs: the robots, every model, the planner
    settings and the output folder. A table and figures already in `out` from other settings
    (`reproduce.json` says which) are replaced only with `overwrite`. With `ray` (a cluster's
    address, or `safediff.reproduce.cluster.LOCAL`) every missing cell first runs as a Ray task."""
    if ray is not None:
        from safediff.reproduce import cluster

        cluster.require_ray()
    out = check_output_folder(out, "reproduce folder")
    models = _prepare(config, checkpoints, planner)
    tables = _tables(config)
    figure2, figure1, record = (
        out / name for name in ("fig2_projection_vs_diffuser.png", "fig1_scale_and_batch.png", "reproduce.json")
    )
    manifest = _manifest(config, planner, models)
    replaced = (out / "table_iii.md", out / SAFETY_TABLE, figure2, figure1, out / "index.html")
    existing = [str(p) for p in replaced if p.exists()]
    if existing and not overwrite:
        recorded = json.loads(record.read_text()) if record.is_file() else None
        if recorded != manifest:
            said = (
                "no reproduce.json says how they were made"
                if recorded is None
                else f"they were made with other settings ({record})"
            )
            raise ValueError(
                f"{out} holds {', '.join(existing)} and {said}; pass --overwrite to replace them, or --out another "
                "folder"
            )
    out.mkdir(parents=True, exist_ok=True)
    _write_text(record, _manifest_text(manifest))
    reproduction = Reproduction(out, planner, models, config.max_steps, progress)
    if ray is not None:
        reproduction.run_missing(requests(config), ray)
    written = []
    for name, (_, render) in tables.items():
        if name == SAFETY_TABLE:  # Fig. 2's cells run before the safety table's others
            written.append(figure_2(reproduction, config, figure2))
        _write_text(out / name, render(reproduction))
        written.append(out / name)
    if figure2 not in written:
        written.append(figure_2(reproduction, config, figure2))
    if sweep_robots(config):
        written.append(figure_1(reproduction, config, figure1))
    videos = rollout_videos(reproduction, config, out / "videos") if config.videos else []
    pictures = {"Fig. 2: Diffuser vs projection": figure2, "Fig. 1: guidance scale and batch size": figure1}
    settings = (
        f"{config.label(config.episodes)}; Fig. 1: {config.label(config.sweep_episodes)}. Planner: "
        + ", ".join(f"{k} {v}" for k, v in recorded_settings(planner).items())
        + f". Models: {', '.join(f'{robot} {kind} {m.fingerprint}' for (robot, kind), m in sorted(models.items()))}."
    )
    page = report.write(
        out,
        settings,
        {title: out / name for name, (title, _) in tables.items()},
        {title: path for title, path in pictures.items() if path in written},
        videos,
        sorted(reproduction.runs.glob("*.json")),
    )
    return [*written, *(video.path for video in videos), page]


def check(config: ReproduceConfig, out: Path, checkpoints: Path, planner: PlannerConfig = PlannerConfig()) -> list[str]:
    """What `reproduce` into `out` would change, found without running or writing anything: each
    cell it would run (no file, or one of other settings), each rollout video it would record,
    and each table or `reproduce.json` it would write other than it is. None: it runs nothing
    and rewrites those files byte for byte (the figures are redrawn from the same cells; their
    PNG bytes depend on matplotlib's version)."""
    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"reproduce folder {out} is not a folder; give the --out of the reproduction to check")
    models = _prepare(config, checkpoints, planner)
    reproduction = Reproduction(out, planner, models, config.max_steps, progress=False)
    problems = [f"cell {name} would run: {why}" for name, why in reproduction.missing(requests(config)).items()]
    record = out / "reproduce.json"
    if not record.is_file() or record.read_text() != _manifest_text(_manifest(config, planner, models)):
        problems.append(f"{record} would be written with other settings (or is missing)")
    if config.videos:
        for request in video_requests(config):
            path = _video_path(out / "videos", reproduction.resolve(request)[0])
            if not path.exists():
                problems.append(f"video {path} would be recorded")
    if any(problem.startswith("cell ") for problem in problems):
        return [*problems, "the tables were not compared: they need the missing cells"]
    for name, (_, render) in _tables(config).items():
        path = out / name
        if not path.is_file() or path.read_text() != render(reproduction):
            problems.append(f"{path} would be written other than it is (or is missing)")
    return problems


def video_requests(config: ReproduceConfig) -> list[Request]:
    """One cell per robot and method whose first episode (seed 0, dynamic) the report shows."""
    methods = config.safety_methods or FIGURE_2_METHODS
    return [Request(robot, "dynamic", method=m, episodes=config.episodes) for robot in config.robots for m in methods]


def _video_path(folder: Path, cell: Cell) -> Path:
    """Named after the cell, so a video already there is the same and is kept."""
    return folder / f"{cell.name}-seed0.mp4"


def rollout_videos(reproduction: Reproduction, config: ReproduceConfig, folder: Path) -> list[report.Video]:
    """One video per robot and method: the first episode (seed 0) of its cell in the dynamic scenario."""
    videos = []
    for request in tqdm(video_requests(config), desc="rollout videos", unit="video", disable=not reproduction.progress):
        cell, models = reproduction.resolve(request)
        path = _video_path(folder, cell)
        if not path.exists():
            frames, _ = record(models, cell.planner, "dynamic", seed=0, max_steps=config.max_steps)
            write_video(path, frames, 1 / models.robot.control_timestep)
        episode = reproduction.cell(request)["per_episode"][0]
        ending = f"{episode['outcome']} after {episode['steps']} steps"
        videos.append(report.Video(path, f"{request.robot}, dynamic, {request.method}: seed 0, {ending}"))
    return videos


def requests(config: ReproduceConfig) -> list[Request]:
    """Every cell of the tables and figures, in the order a local run meets them."""
    return [
        *(request for s in ("value", *config.selections) for request in table_iii_requests(config, s)),
        *(request for robot in config.robots for request in figure_2_requests(config, robot)),
        *safety_requests(config),
        *(request for robot in sweep_robots(config) for request in figure_1_requests(config, robot)),
    ]
