"""The cells of `safediff reproduce`: which settings name them, and that every committed cell is
found again by its key (a renamed cell would run again, and the committed results would no
longer be the ones the tables say)."""

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from safediff.cells import recorded_settings, settings_key
from safediff.planning import PlannerConfig
from safediff.reproduce import Cell

ROOT = Path(__file__).parent.parent
COMMITTED_RUNS = (ROOT / "results" / "runs", ROOT / "examples" / "unicycle" / "results" / "runs")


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
            PlannerConfig(**key["settings"]),
            key["episodes"],
            key["episode_limit"],
            key["models"],
        )
        assert cell.key() == key and path.name == f"{cell.name}.json"


def test_a_methods_own_setting_enters_only_its_own_cells_key():
    for method, setting in (
        ("feasible", {"evade_steps": 3}),
        ("cbf", {"barrier_rate": 0.5}),
        ("mppi", {"samples": 64}),
        ("oracle", {"samples": 64}),
    ):
        own = PlannerConfig(method=method)
        assert settings_key(replace(own, **setting)) != settings_key(own)
        # the projection's cells keep their names
        assert settings_key(replace(PlannerConfig(), **setting)) == settings_key(PlannerConfig())


def test_a_setting_added_later_is_recorded_and_keyed_only_away_from_its_default():
    assert "selection" not in recorded_settings(PlannerConfig())  # cells written before it keep their names
    assert "selection" not in settings_key(PlannerConfig())
    assert settings_key(PlannerConfig(selection="unmoved"))["selection"] == "unmoved"
    assert recorded_settings(PlannerConfig(selection="unmoved"))["selection"] == "unmoved"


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
