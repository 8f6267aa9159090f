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
- Rollouts: one video per robot and method (the first episode of its dynamic cell), one per
  cell and way of failing (its first collision, exit and time-out, `videos/failures/`), and
  `index.html`, the page that shows everything (`safediff.reproduce.report`).
- Safety: every method (the Diffuser baseline, the paper's projection, SafeDiffuser's barrier,
  the feasible projection, MPPI on the learned forward model, and the oracle MPC on the true
  dynamics) on both robots, static and dynamic, w/ ID: success, collisions, timesteps,
  tracking error, clearance over every physics substep, fallback steps and latency.
- Beyond the paper, where the configuration asks for them: the stress table (every safety method
  on harder scenarios, `stress_scenarios`), the robustness table and its heat map (the dynamic
  scenario with the simulated robot perturbed, `perturbations`), and the layouts table (every
  safety method on a layouts file, `layouts`). A method from outside the package (`--methods
  module:ATTRIBUTE`) is a column like the package's own.

Every success rate is given with its 95 % Wilson interval, so a reader sees which differences
are larger than the sampling error of the episodes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from functools import partial
from pathlib import Path

from tqdm import tqdm

import envs
from envs.files import write_atomically
from envs.video import write_video
from safediff.reproduce import report
from safediff.evaluation.records import recorded_settings
from safediff.devices import torch_device
from safediff.paths import check_output_folder
from safediff.models.checkpoint import Models
from safediff.planning import METHODS, NEEDS_DYNAMICS, PlannerConfig
from safediff.evaluation.videos import record

from safediff.reproduce.config import BEYOND_THE_PAPER, ReproduceConfig, TRAJECTORY_LABELS
from safediff.reproduce.cache import Cell, Request, Reproduction
from safediff.reproduce.tables import (
    SELECTION_LABELS,
    layouts_requests,
    layouts_table,
    robustness_requests,
    robustness_table,
    safety_requests,
    safety_table,
    stress_requests,
    stress_table,
    table_iii,
    table_iii_requests,
)
from safediff.reproduce.plots import (
    FIGURE_2_METHODS,
    sweep_robots,
    figure_1_requests,
    figure_1,
    figure_2_requests,
    figure_2,
    robustness_figure,
)


def _manifest(config: ReproduceConfig, planner: PlannerConfig, models: dict[tuple[str, str], Models]) -> dict:
    defaults = ReproduceConfig(config.name, config.episodes, config.sweep_episodes)
    manifest = {
        # What changes the numbers of the files there: videos and further Table IIIs only add files.
        "reproduce": {
            k: v
            for k, v in asdict(config).items()
            if k not in ("videos", "selections") and not (k in BEYOND_THE_PAPER and v == getattr(defaults, k))
        },
        "planner": recorded_settings(planner),
        "models": {f"{robot} {kind}": m.fingerprint for (robot, kind), m in sorted(models.items())},
        **_device_record(models),
    }
    return json.loads(json.dumps(manifest))  # as it reads back from its file


def _device_record(models: dict[tuple[str, str], Models]) -> dict:
    """Where the networks ran, where that is not the CPU (a CPU reproduction records what it did before
    there was a choice)."""
    devices = {m.device.type for m in models.values()} - {"cpu"}  # one for all the models (`_prepare`)
    return {"device": devices.pop()} if devices else {}


def _manifest_text(manifest: dict) -> str:
    return json.dumps(manifest, indent=2) + "\n"


def _write_text(path: Path, text: str) -> None:
    """Atomically: another run into the folder (or index.html, which copies the tables) never reads half of it."""
    write_atomically(path, lambda partial: partial.write_text(text))


SAFETY_TABLE = "safety.md"
STRESS_TABLE = "stress.md"
ROBUSTNESS_TABLE = "robustness.md"
LAYOUTS_TABLE = "layouts.md"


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
        **(
            {STRESS_TABLE: ("Stress: harder scenarios", partial(stress_table, config=config))}
            if config.stress_scenarios and config.safety_methods
            else {}
        ),
        **(
            {ROBUSTNESS_TABLE: ("Robustness: model mismatch", partial(robustness_table, config=config))}
            if config.perturbations and config.methods_of_robustness
            else {}
        ),
        **(
            {LAYOUTS_TABLE: ("Your layouts", partial(layouts_table, config=config))}
            if config.layouts and config.safety_methods
            else {}
        ),
    }


def _prepare(
    config: ReproduceConfig, checkpoints: Path, planner: PlannerConfig, device: str = "cpu"
) -> dict[tuple[str, str], Models]:
    """The models of every cell, on `device`, with the robots, trajectory kinds, selections, methods and
    planner settings checked: everything that can be wrong, before any work."""
    device = torch_device(device)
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
    unknown_methods = ({*config.safety_methods, *config.methods_of_robustness}) - set(METHODS)
    if unknown_methods:
        raise ValueError(f"unknown methods {sorted(unknown_methods)}; valid methods: {list(METHODS)}")
    for scenario in config.stress_scenarios:
        envs.scenario(scenario)  # a clear error for an unknown scenario, before any work
    for robot in config.robots if config.layouts is not None else ():  # a bad file refused before any work
        spec = envs.robot_spec(robot)
        envs.load_layouts(config.layouts, spec.arena, robot_radius=spec.radius)
    for condition in config.perturbations:
        if envs.Perturbation.parse(condition.split()).nominal:
            raise ValueError(f"robustness condition {condition!r} perturbs nothing; give NAME=VALUE items that do")
    needed = sorted(
        {(robot, kind) for robot in config.robots for kind in config.trajectories}
        | {(robot, "states") for robot in config.robots}
        | {(robot, "states") for robot in robots_of_sweep}
    )
    dynamics = bool(set(config.safety_methods) & set(NEEDS_DYNAMICS))
    models = {
        (robot, kind): Models.load(Path(checkpoints) / robot, robot, kind, dynamics=dynamics and kind == "states").to(
            device
        )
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
    device: str = "cpu",
) -> list[Path]:
    """Table III, then Fig. 2, the safety table, then Fig. 1 (the longest); returns the files written.

    Everything is checked before the first cell runs: the robots, every model, the planner
    settings and the output folder. A table and figures already in `out` from other settings
    (`reproduce.json` says which) are replaced only with `overwrite`. With `ray` (a cluster's
    address, or `safediff.reproduce.cluster.LOCAL`) every missing cell first runs as a Ray task; with
    `device` a GPU ("cuda"), the networks of every cell run there, and cells made so are kept apart from
    the CPU's (their key names the device)."""
    if ray is not None and torch_device(device).type != "cpu":
        raise ValueError(f"device {device} plans on this machine's GPU, ray on the cluster's CPUs: leave one out")
    if ray is not None:
        from safediff.reproduce import cluster

        cluster.require_ray()
    out = check_output_folder(out, "reproduce folder")
    models = _prepare(config, checkpoints, planner, device)
    tables = _tables(config)
    figure2, figure1, robustness, record = (
        out / name
        for name in ("fig2_projection_vs_diffuser.png", "fig1_scale_and_batch.png", "robustness.png", "reproduce.json")
    )
    manifest = _manifest(config, planner, models)
    replaced = (
        out / "table_iii.md",
        out / SAFETY_TABLE,
        out / STRESS_TABLE,
        out / ROBUSTNESS_TABLE,
        out / LAYOUTS_TABLE,
        figure2,
        figure1,
        robustness,
        out / "index.html",
    )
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
    reproduction = Reproduction(out, planner, models, config.max_steps, progress, config.perturbation)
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
    if ROBUSTNESS_TABLE in tables:
        written.append(robustness_figure(reproduction, config, robustness))
    if sweep_robots(config):
        written.append(figure_1(reproduction, config, figure1))
    videos = rollout_videos(reproduction, config, out / "videos") if config.videos else []
    failures = failure_videos(reproduction, config, out / FAILURE_VIDEOS) if config.videos else {}
    pictures = {
        "Fig. 2: Diffuser vs projection": figure2,
        "Robustness: success under model mismatch": robustness,
        "Fig. 1: guidance scale and batch size": figure1,
    }
    settings = (
        f"{config.label(config.episodes)}; Fig. 1: {config.label(config.sweep_episodes)}. Planner: "
        + ", ".join(f"{k} {v}" for k, v in recorded_settings(planner).items())
        + f". Models: {', '.join(f'{robot} {kind} {m.fingerprint}' for (robot, kind), m in sorted(models.items()))}."
        + (f" Every cell's robot perturbed: {' '.join(config.perturb)}." if config.perturb else "")
    )
    page = report.write(
        out,
        settings,
        {title: out / name for name, (title, _) in tables.items()},
        {title: path for title, path in pictures.items() if path in written},
        videos,
        {path: failures.get(path.stem, []) for path in sorted(reproduction.runs.glob("*.json"))},
    )
    failed = [video.path for cell in failures.values() for video in cell]
    return [*written, *(video.path for video in videos), *failed, page]


def check(
    config: ReproduceConfig,
    out: Path,
    checkpoints: Path,
    planner: PlannerConfig = PlannerConfig(),
    device: str = "cpu",
) -> list[str]:
    """What `reproduce` into `out` would change, found without running or writing anything: each
    cell it would run (no file, or one of other settings), each cell file it would read for nothing
    (left by other settings: the page lists every cell file), each rollout video it would record,
    and each table or `reproduce.json` it would write other than it is. None: it runs nothing
    and rewrites those files byte for byte (the figures are redrawn from the same cells; their
    PNG bytes depend on matplotlib's version)."""
    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"reproduce folder {out} is not a folder; give the --out of the reproduction to check")
    models = _prepare(config, checkpoints, planner, device)
    reproduction = Reproduction(out, planner, models, config.max_steps, False, config.perturbation)
    problems = [f"cell {name} would run: {why}" for name, why in reproduction.missing(requests(config)).items()]
    read = {reproduction.resolve(request)[0].name for request in requests(config)}
    problems += [
        f"cell file {path} is read by no table or figure of this reproduce, and its page would list it: remove it"
        for path in sorted(reproduction.runs.glob("*.json"))
        if path.stem not in read
    ]
    record = out / "reproduce.json"
    if not record.is_file() or record.read_text() != _manifest_text(_manifest(config, planner, models)):
        problems.append(f"{record} would be written with other settings (or is missing)")
    if config.videos:
        for request in video_requests(config):
            path = _video_path(out / "videos", reproduction.resolve(request)[0])
            if not path.exists():
                problems.append(f"video {path} would be recorded")
    if any(problem.startswith("cell ") for problem in problems):
        return [*problems, "the tables and failure videos were not compared: they need the missing cells"]
    if config.videos:
        for cell, _, episode in _failures(reproduction, config):
            if _recorded(out / FAILURE_VIDEOS, cell, episode["seed"]) is None:
                problems.append(f"video {_failure_path(out / FAILURE_VIDEOS, cell, episode['seed'])} would be recorded")
    for name, (_, render) in _tables(config).items():
        path = out / name
        if not path.is_file() or path.read_text() != render(reproduction):
            problems.append(f"{path} would be written other than it is (or is missing)")
    return problems


def video_requests(config: ReproduceConfig) -> list[Request]:
    """One cell per robot and method whose first episode (seed 0, dynamic) the report shows."""
    methods = config.safety_methods or FIGURE_2_METHODS
    return [Request(robot, "dynamic", method=m, episodes=config.episodes) for robot in config.robots for m in methods]


FAILURE_VIDEOS = "videos/failures"  # in the reproduce folder
FAILURE_VIDEO_SIZE = (320, 240)  # pixels: one video per cell and way of failing, linked from the page
FAILURE_VIDEO_CRF = 36  # H.264 rate factor: a seventh of the default bytes, the obstacles and plans still clear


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


def first_failures(summary: dict) -> list[dict]:
    """The first episode of each way the cell's episodes failed (collision, out of bounds, time-out),
    in the order they first fail: what its failure videos show."""
    first: dict[str, dict] = {}
    for episode in summary["per_episode"]:
        if episode["outcome"] != envs.Outcome.SUCCESS.value:
            first.setdefault(episode["outcome"], episode)
    return list(first.values())


def _failure_path(folder: Path, cell: Cell, seed: int, alone: str | None = None) -> Path:
    """Named after the cell and the episode, so a video already there is the same and is kept; `alone`:
    how the episode ended when the video ran it on its own, where that is not how it ended in the cell."""
    return folder / f"{cell.name}-seed{seed}{'' if alone is None else f'-alone-{alone}'}.mp4"


def _recorded(folder: Path, cell: Cell, seed: int) -> Path | None:
    """The video of the cell's episode `seed` already there, if any."""
    endings = (None, *(outcome.value for outcome in envs.Outcome), "stopped")
    return next((p for p in (_failure_path(folder, cell, seed, e) for e in endings) if p.exists()), None)


def _failures(reproduction: Reproduction, config: ReproduceConfig) -> list[tuple[Cell, Models, dict]]:
    """Every cell of the reproduction once, with each of its first failing episodes; the cells are read
    (or run, where missing)."""
    found, seen = [], set()
    for request in requests(config):
        cell, models = reproduction.resolve(request)
        if cell.name not in seen:
            seen.add(cell.name)
            found += [(cell, models, episode) for episode in first_failures(reproduction.cell(request))]
    return found


def failure_videos(reproduction: Reproduction, config: ReproduceConfig, folder: Path) -> dict[str, list[report.Video]]:
    """By cell name, a video of the first episode of each way the cell's episodes failed, recorded where
    missing (smaller than the rollouts': there are many). The video runs the episode again alone; where
    it ends otherwise than the cell's episode did (a batch's arithmetic is not one episode's, bit for
    bit), its name and caption say how, and a warning too."""
    failures = _failures(reproduction, config)
    missing = [f for f in failures if _recorded(folder, f[0], f[2]["seed"]) is None]
    videos: dict[str, list[report.Video]] = {}
    with tqdm(total=len(missing), desc="failure videos", unit="video", disable=not reproduction.progress) as bar:
        for cell, models, episode in failures:
            seed = episode["seed"]
            path = _recorded(folder, cell, seed)
            if path is None:
                frames, outcome = record(
                    models,
                    cell.planner,
                    cell.scenario,
                    seed,
                    *FAILURE_VIDEO_SIZE,
                    max_steps=config.max_steps,
                    **reproduction.episode_options(cell, seed),
                )
                ended = "stopped" if outcome is None else outcome.value
                path = _failure_path(folder, cell, seed, None if ended == episode["outcome"] else ended)
                path.parent.mkdir(parents=True, exist_ok=True)
                write_video(path, frames, 1 / models.robot.control_timestep, crf=FAILURE_VIDEO_CRF)
                if ended != episode["outcome"]:
                    tqdm.write(
                        f"warning: {path.name} ends in {ended}, where the cell's episode {seed} ended in "
                        f"{episode['outcome']} (run alone, not in its batch)"
                    )
                bar.update()
            caption = f"{episode['outcome']}, seed {seed}, step {episode['steps']}"
            if "-alone-" in path.name:
                caption += f" (the video, run alone, ends in {path.stem.rsplit('-alone-', 1)[1]})"
            videos.setdefault(cell.name, []).append(report.Video(path, caption))
    return videos


def requests(config: ReproduceConfig) -> list[Request]:
    """Every cell of the tables and figures, in the order a local run meets them."""
    return [
        *(request for s in ("value", *config.selections) for request in table_iii_requests(config, s)),
        *(request for robot in config.robots for request in figure_2_requests(config, robot)),
        *safety_requests(config),
        *stress_requests(config),
        *robustness_requests(config),
        *layouts_requests(config),
        *(request for robot in sweep_robots(config) for request in figure_1_requests(config, robot)),
    ]
