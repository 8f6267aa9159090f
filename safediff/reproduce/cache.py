"""The cells of a reproduction: each one closed-loop evaluation, kept in `<out>/runs/<cell>.json`
under the key of everything that changes its numbers, read back instead of run again, and claimed
by one process at a time."""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from tqdm import tqdm

import envs
from envs.files import write_atomically
from safediff.evaluation.records import settings_key
from safediff.reproduce.claims import Claim
from safediff.evaluation.episodes import evaluate, layouts_digest
from safediff.models.checkpoint import Models
from safediff.planning import WITHOUT_DIFFUSION, NEEDS_DYNAMICS, PlannerConfig
from safediff.planning.methods import with_method_defaults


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
    perturb: tuple[tuple[str, float], ...] = ()  # the simulated robot's mismatch (`envs.Perturbation.describe`)
    layouts: str = ""  # the fixed layouts' digest (`layouts_digest`); "": layouts drawn by the seeds
    device: str = "cpu"  # where the networks ran, by type: a GPU's arithmetic is not the CPU's, bit for bit
    goal_radius: float = envs.DEFAULT_GOAL_RADIUS  # the protocol's, scaled with the arena (`envs.goal_radius_of`)
    rules: str = ""  # the scenario's rules scaled to the robot (JSON of `Scenario.describe`); "": the paper's

    def key(self) -> dict:
        """Everything that changes the cell's numbers; stored in its file, hashed into its name. A cell of
        the paper's protocol (no perturbation, drawn layouts, on the CPU) has the key it had before those
        existed, and so does a robot that draws its layouts by the paper's rules."""
        beyond_the_paper = ("perturb", "layouts", "device", "goal_radius", "rules")
        fields = {k: v for k, v in asdict(self).items() if k not in ("planner", "trajectory", *beyond_the_paper)}
        beyond = {
            **({"perturb": dict(self.perturb)} if self.perturb else {}),
            **({"layouts": self.layouts} if self.layouts else {}),
            **({"device": self.device} if self.device != "cpu" else {}),
            **({"goal_radius": self.goal_radius} if self.goal_radius != envs.DEFAULT_GOAL_RADIUS else {}),
            **({"scenario_rules": json.loads(self.rules)} if self.rules else {}),
        }
        return {**fields, "kind": self.trajectory, "seed": 0, "settings": settings_key(self.planner), **beyond}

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
    perturb: tuple[tuple[str, float], ...] = ()  # the simulated robot's mismatch, as `envs.Perturbation` names it
    layouts: str | None = None  # a layouts file (`envs.load_layouts`): episode e on its layout e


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
        perturb: envs.Perturbation = envs.Perturbation(),
    ):
        self.runs, self.planner, self.models, self.max_steps, self.progress = (
            Path(out) / "runs",
            planner,
            models,
            max_steps,
            progress,
        )
        self.perturb = perturb  # every cell's, but where a request names its own (the robustness table's)
        self._layouts: dict[tuple[str, str, str], str] = {}  # their digest by (file, robot, scenario)
        self._layouts_by_digest: dict[str, list[envs.Layout]] = {}  # what a cell's key names them by

    def resolve(self, request: Request) -> tuple[Cell, Models]:
        """The cell's full key and the models it runs with."""
        models = self.models[(request.robot, request.trajectory)]
        if request.method not in NEEDS_DYNAMICS:  # the cell names the weights its method uses, and only those
            models = replace(models, dynamics=None)
        settings = with_method_defaults(replace(self.planner, **dict(request.planner), method=request.method), models)
        weights = (
            models.fingerprint_of("dynamics") if request.method in WITHOUT_DIFFUSION else models.fingerprint
        )  # the MPC reads only the horizon of the others
        if settings.denoising.sampler == "distilled":
            weights += "-" + models.fingerprint_of("distilled")
        cell = Cell(
            request.robot,
            request.scenario,
            request.method,
            request.trajectory,
            settings,
            request.episodes,
            self.max_steps or models.robot.episode_steps,
            weights,
            tuple(sorted((request.perturb or tuple(self.perturb.describe().items())))),
            self._digest(request),
            models.device.type,
            envs.goal_radius_of(models.robot),
            self._rules(request.scenario, models.robot),
        )
        return cell, models

    @staticmethod
    def _rules(scenario: str, robot: envs.RobotSpec) -> str:
        """The scenario's rules as the robot draws its layouts by them, where they are not the paper's."""
        papers = envs.scenario(scenario)
        scaled = papers.for_robot(robot)
        return "" if scaled == papers else json.dumps(scaled.describe(), sort_keys=True)

    def _digest(self, request: Request) -> str:
        """The digest of the request's fixed layouts ("" for none), read and checked for its robot and
        scenario once."""
        if request.layouts is None:
            return ""
        found = (request.layouts, request.robot, request.scenario)
        if found not in self._layouts:
            robot = envs.robot_spec(request.robot)
            layouts = envs.load_layouts(
                request.layouts, robot.arena, robot_radius=robot.radius, scenario=envs.scenario(request.scenario)
            )
            self._layouts[found] = digest = layouts_digest(layouts)
            self._layouts_by_digest[digest] = layouts
        return self._layouts[found]

    def episode_options(self, cell: Cell, seed: int) -> dict:
        """What the cell's episode `seed` runs on besides its seed, as `evaluation.videos.record` takes
        it: its fixed layout (None: drawn by the seed) and the simulated robot's mismatch."""
        layouts = self._layouts_by_digest.get(cell.layouts)
        return {
            "layout": None if layouts is None else layouts[seed],  # episode e is seed e, on layout e
            "perturb": envs.Perturbation.from_mapping(dict(cell.perturb)),
        }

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
        layouts = self._layouts_by_digest.get(cell.layouts)
        return models, cell.scenario, cell.planner, cell.episodes, self.max_steps, cell.perturb, layouts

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
    perturb: tuple[tuple[str, float], ...] = (),
    layouts: list[envs.Layout] | None = None,
    progress: bool = False,
) -> dict:
    """One cell (its method is the planner's), run here or as a Ray task: the same call either way."""
    mismatch = envs.Perturbation.from_mapping(dict(perturb))
    return evaluate(
        models, scenario, planner, episodes, max_steps=max_steps, progress=progress, perturb=mismatch, layouts=layouts
    )
