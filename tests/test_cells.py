"""The cells of `safediff reproduce`: which settings name them, and that every committed cell is
found again by its key (a renamed cell would run again, and the committed results would no
longer be the ones the tables say)."""

import json
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from helpers import _no_work
from safediff import paths
from safediff.evaluation.records import recorded_settings, settings_key
from safediff.models.checkpoint import Models
from safediff.cli import main
from safediff.planning import NEEDS_DYNAMICS, PlannerConfig, load_method
from safediff.reproduce.config import REPRODUCE_PRESETS
from safediff.reproduce.cache import Cell, Reproduction
from safediff.reproduce.driver import requests
from safediff.reproduce.tables import (
    beyond_the_paper,
    robustness_table,
    safety_table,
    selection_label,
    stress_table,
    table_iii,
)

ROOT = Path(__file__).parent.parent
RESULTS = ROOT / "results"
COMMITTED_RUNS = (RESULTS / "runs", ROOT / "examples" / "unicycle" / "results" / "runs")
# How results/ was made (its reproduce.json; docs/results.md): the full preset, Fig. 1 with 20 episodes a cell,
# the package's methods and the potential field of examples/, the stress and robustness tables with 20 a cell.
OUTSIDE = "safediff_potential_field:planner"  # importable: tests/conftest.py puts examples/potential_field on the path
METHODS = ("diffuser", "projection", "cbf", "feasible", "mppi", "oracle")
CONDITIONS = ("mass=0.5", "mass=0.8", "mass=1.25", "mass=2", "gain=0.5", "gain=2", "delay=1", "delay=2", "noise=0.05")
ROBUSTNESS = ("diffuser", "projection", "cbf", "feasible", "oracle")
RECORDED = [  # with --out results
    *("--sweep-robots", "point_mass", "quadrotor2d", "--sweep-episodes", "20", "--methods", *METHODS, OUTSIDE),
    *("--stress-scenarios", "crowded", "gaps", "--stress-episodes", "20", "--perturbations", *CONDITIONS),
    *("--robustness-methods", *ROBUSTNESS, OUTSIDE, "--robustness-episodes", "20"),
]
RECORDED_CONFIG = replace(
    REPRODUCE_PRESETS["full"],
    sweep_robots=("point_mass", "quadrotor2d"),
    sweep_episodes=20,
    safety_methods=(*METHODS, load_method(OUTSIDE).name),
    stress_scenarios=("crowded", "gaps"),
    stress_episodes=20,
    perturbations=CONDITIONS,
    robustness_methods=(*ROBUSTNESS, "potential_field"),
    robustness_episodes=20,
)


@pytest.mark.parametrize("runs", COMMITTED_RUNS, ids=lambda runs: str(runs.relative_to(ROOT)))
def test_every_committed_cell_is_found_again_by_its_key(runs):
    """A setting added for one method must not rename (and so rerun) every committed result."""
    cells = sorted(runs.glob("*.json"))
    assert cells, f"{runs} holds committed cells"
    for path in cells:
        key = json.loads(path.read_text())["key"]
        cell = Cell(
            key["robot"],
            key["scenario"],
            key["method"],
            key["kind"],
            PlannerConfig().with_settings(**key["settings"]),
            key["episodes"],
            key["episode_limit"],
            key["models"],
            tuple(sorted(key.get("perturb", {}).items())),
            key.get("layouts", ""),
            key.get("device", "cpu"),
        )
        assert cell.key() == key and path.name == f"{cell.name}.json"


def test_a_cell_run_on_a_gpu_is_kept_apart_from_the_cpus():
    """A GPU's arithmetic is not the CPU's bit for bit: its cells are never read back as the CPU's, and the
    CPU's keep the names they had before there was a choice."""
    cpu = Cell("point_mass", "dynamic", "feasible", "states", PlannerConfig(method="feasible"), 100, 60, "abc")
    gpu = replace(cpu, device="cuda")
    assert "device" not in cpu.key() and gpu.key() == {**cpu.key(), "device": "cuda"}
    assert gpu.name != cpu.name


def test_a_methods_own_setting_enters_only_its_own_cells_key():
    for method, setting in (
        ("feasible", {"evade_steps": 3}),
        ("cbf", {"barrier_rate": 0.5}),
        ("mppi", {"samples": 64}),
        ("oracle", {"oracle_samples": 32}),
    ):
        own = PlannerConfig(method=method)
        assert settings_key(own.with_settings(**setting)) != settings_key(own)
        # the projection's cells keep their names
        assert settings_key(PlannerConfig().with_settings(**setting)) == settings_key(PlannerConfig())


def test_a_setting_added_later_is_recorded_and_keyed_only_away_from_its_default():
    assert "selection" not in recorded_settings(PlannerConfig())  # cells written before it keep their names
    assert "selection" not in settings_key(PlannerConfig())
    assert settings_key(PlannerConfig(selection="unmoved"))["selection"] == "unmoved"
    assert recorded_settings(PlannerConfig(selection="unmoved"))["selection"] == "unmoved"


def test_the_warm_start_from_the_chosen_plan_the_escape_samples_and_the_ranking_leave_older_cells_alone():
    """All three were added after results were written: at their defaults every cell keeps its name;
    away from them they key the cells they change (the escape samples only `feasible`'s)."""
    feasible = PlannerConfig(method="feasible")
    for setting, value in (("warm_from_chosen", 8), ("escape_samples", 8), ("ranking", "cost-to-go")):
        assert setting not in recorded_settings(feasible) and setting not in settings_key(feasible)
        assert settings_key(feasible.with_settings(**{setting: value}))[setting] == value
    oracle = PlannerConfig(method="oracle")
    assert settings_key(oracle.with_settings(warm_from_chosen=8, ranking="cost-to-go")) == settings_key(oracle)
    with pytest.raises(ValueError, match="unknown ranking 'nearest'"):
        PlannerConfig(ranking="nearest").check(20)
    assert settings_key(PlannerConfig().with_settings(escape_samples=8)) == settings_key(PlannerConfig())
    assert settings_key(PlannerConfig().with_settings(warm_from_chosen=8))["warm_from_chosen"] == 8


def test_a_table_header_names_the_settings_beyond_the_paper_only_where_they_are_set():
    assert beyond_the_paper(PlannerConfig()) == "" and selection_label("value", PlannerConfig()) == (
        "the safe plan of highest value (the paper's selection)"
    )
    car = PlannerConfig().with_settings(ranking="cost-to-go", warm_from_chosen=16, escape_samples=256)
    note = beyond_the_paper(car)
    assert all(part in note for part in ("ranked by cost-to-go", "16 plans", "256 escape samples"))
    assert "value" not in selection_label("value", car)


def test_a_method_the_rules_do_not_know_keys_every_setting():
    """A method registered later may read any setting: no setting it reads is left out of its key."""
    key = settings_key(PlannerConfig(method="toy"))
    assert {"samples", "barrier_rate", "evade_steps"} <= set(key)


@dataclass(frozen=True)
class _MppiSettings:
    samples: int = 256
    noise_hold: int = 5


@dataclass(frozen=True)
class _Grouped:
    method: str = "projection"
    batch: int = 16
    mppi: _MppiSettings = field(default_factory=_MppiSettings)


def test_settings_grouped_in_their_own_dataclass_keep_their_cells_names():
    """A method's settings moved into a dataclass of their own are keyed as if they were flat."""
    flat = {"method": "mppi", "batch": 16, "samples": 64, "noise_hold": 5}
    assert settings_key(_Grouped(method="mppi", mppi=_MppiSettings(samples=64))) == flat
    assert settings_key(_Grouped()) == {"method": "projection", "batch": 16}


@pytest.fixture
def committed_copy(tmp_path, monkeypatch) -> Path:
    """A copy of results/ (nothing committed is touched), in which no cell may run and no video be recorded."""
    _no_work(monkeypatch, "safediff.reproduce.cache", "_evaluate_cell")
    _no_work(monkeypatch, "safediff.reproduce.driver", "record")
    return Path(shutil.copytree(RESULTS, tmp_path / "results"))


def _command(out: Path, *more: str) -> list[str]:
    return ["reproduce", "--out", str(out), *RECORDED, *more]


def test_every_cell_of_the_recorded_reproduction_is_found_by_its_key_and_gives_the_committed_tables(committed_copy):
    """The shipped models, the recorded settings: every request resolves to a committed cell file whose
    stored key is the one computed now, and the tables rendered from those cells are the committed ones."""
    config, root = RECORDED_CONFIG, paths.checkpoint_root()
    models = {
        (robot, kind): Models.load(root / robot, robot, kind, dynamics=kind == "states")
        for robot in config.robots
        for kind in config.trajectories
    }
    reproduction = Reproduction(committed_copy, PlannerConfig(), models, progress=False)
    wanted = requests(config)
    # Table IIIs, Fig. 2, safety, stress, robustness (nominal and 9 conditions), Fig. 1
    assert len(wanted) == 2 * 8 + 2 * 4 + 2 * 2 * 8 + 2 * 2 * 7 + 2 * 6 * 10 + 2 * 25
    methods = set()
    for request in wanted:
        cell, _ = reproduction.resolve(request)
        path = committed_copy / "runs" / f"{cell.name}.json"
        assert path.is_file(), f"{request} has no committed cell ({path.name})"
        assert json.loads(path.read_text())["key"] == cell.key()
        methods.add(request.method)
    assert methods >= set(NEEDS_DYNAMICS) | {"projection", "diffuser", "cbf", "oracle"}
    for name, text in (
        ("table_iii.md", table_iii(reproduction, config)),
        ("table_iii_unmoved.md", table_iii(reproduction, config, "unmoved")),
        ("safety.md", safety_table(reproduction, config)),
        ("stress.md", stress_table(reproduction, config)),
        ("robustness.md", robustness_table(reproduction, config)),
    ):
        assert text == (RESULTS / name).read_text(), f"{name} rendered from the committed cells differs"


def test_the_recorded_command_reruns_no_cell_and_rewrites_every_table_byte_for_byte(committed_copy):
    runs = {path.name: path.read_bytes() for path in (committed_copy / "runs").iterdir()}
    assert main(_command(committed_copy)) == 0
    tables = ("table_iii.md", "table_iii_unmoved.md", "safety.md", "stress.md", "robustness.md")
    for name in (*tables, "reproduce.json", "index.html"):
        assert (committed_copy / name).read_bytes() == (RESULTS / name).read_bytes(), f"{name} was rewritten otherwise"
    assert {path.name: path.read_bytes() for path in (committed_copy / "runs").iterdir()} == runs


def test_reproduce_check_says_the_committed_results_are_complete_and_lists_what_is_not(committed_copy, capsys):
    assert main(_command(committed_copy, "--check")) == 0
    assert "would run no cell" in capsys.readouterr().out
    gone = next((committed_copy / "runs").glob("quadrotor2d-empty-projection-states-B4-s1000-n20-*.json"))
    gone.unlink()
    assert main(_command(committed_copy, "--check")) == 1
    out = capsys.readouterr().out
    assert f"cell {gone.stem} would run: no file" in out and "the tables and failure videos were not compared" in out
    shutil.copy(RESULTS / "runs" / gone.name, gone)
    (committed_copy / "safety.md").write_text("edited\n")
    assert main(_command(committed_copy, "--check")) == 1
    assert f"{committed_copy / 'safety.md'} would be written other than it is" in capsys.readouterr().out
    assert (committed_copy / "safety.md").read_text() == "edited\n"  # --check writes nothing
    (committed_copy / "safety.md").write_text((RESULTS / "safety.md").read_text())
    stray = committed_copy / "runs" / f"{gone.stem[:-10]}0000000000.json"  # a cell of other settings, left behind
    shutil.copy(gone, stray)
    assert main(_command(committed_copy, "--check")) == 1
    assert f"cell file {stray} is read by no table or figure of this reproduce" in capsys.readouterr().out
    stray.unlink()
    failure = next((committed_copy / "videos" / "failures").glob(f"{gone.stem}-seed*.mp4"))
    failure.unlink()
    assert main(_command(committed_copy, "--check")) == 1
    assert f"video {failure} would be recorded" in capsys.readouterr().out
    assert main(_command(committed_copy, "--check", "--overwrite")) == 2
    assert "--check runs and writes nothing: leave out --overwrite and --ray" in capsys.readouterr().err
