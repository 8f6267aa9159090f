"""Reproduce's cell files: cells of other settings kept side by side, a damaged one moved aside and run
again, and a folder of another run's tables refused before any episode."""

import json
from dataclasses import replace

import pytest

from helpers import _no_work
from safediff.planning import PlannerConfig
from safediff.reproduce.cache import Reproduction, Request

CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False)  # untraced: tracing costs more than these short episodes


def test_cells_of_other_settings_are_kept_beside_each_other(smoke_models, tmp_path):
    models = {("point_mass", "states"): smoke_models["states"]}
    first = Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    )
    files = sorted((tmp_path / "runs").glob("*.json"))
    other = Reproduction(tmp_path, replace(CONFIG, warm_start=1), models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    )
    assert len(sorted((tmp_path / "runs").glob("*.json"))) == 2
    assert json.loads(files[0].read_text())["settings"]["warm_start"] == 2 and other["settings"]["warm_start"] == 1
    assert Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False).cell(
        Request("point_mass", "empty", episodes=1)
    ) == {"key": json.loads(files[0].read_text())["key"], **first}


def test_a_damaged_cell_file_is_named_moved_aside_and_run_again(smoke_models, tmp_path):
    models = {("point_mass", "states"): smoke_models["states"]}
    reproduction = Reproduction(tmp_path, CONFIG, models, max_steps=6, progress=False)
    reproduction.cell(Request("point_mass", "empty", episodes=1))
    (cell,) = (tmp_path / "runs").glob("*.json")
    cell.write_text('{"key": {"robot": "point')
    with pytest.warns(UserWarning, match=f"cell file {cell}: it cannot be read.*moved to {cell}.damaged"):
        again = reproduction.cell(Request("point_mass", "empty", episodes=1))
    assert again["episodes"] == 1 and json.loads(cell.read_text())["key"]["episodes"] == 1
    assert cell.with_name(cell.name + ".damaged").read_text() == '{"key": {"robot": "point'


def test_reproduce_refuses_a_folder_whose_table_has_other_settings(smoke_models, tmp_path, monkeypatch):
    from safediff.reproduce.config import ReproduceConfig
    from safediff.reproduce.driver import reproduce

    _no_work(monkeypatch, "safediff.reproduce.cache", "evaluate")
    (tmp_path / "table_iii.md").write_text("a table of other settings")
    config = ReproduceConfig("test", episodes=1, sweep_episodes=1, robots=("point_mass",))
    with pytest.raises(ValueError, match="no reproduce.json says how they were made.*--overwrite"):
        reproduce(config, tmp_path, smoke_models["states"].diffusion_path.parent.parent, CONFIG, progress=False)
    assert (tmp_path / "table_iii.md").read_text() == "a table of other settings"
