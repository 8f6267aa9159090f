"""The protocol's options through `safediff evaluate` and `reproduce`: a layouts file drives exactly its
layouts (a bad line refused with its number), going on after contact counts the cost of every contact
step, a perturbation is recorded and changes the episodes (a nominal one changes nothing), and the stress
and robustness tables hold a row for every method."""

import json

import numpy as np
import pytest

import envs
from safediff.cli import main
from safediff.planning import methods
from safediff.reproduce.driver import reproduce
from helpers import tiny_reproduction

MODULE = __name__


def towards_goal(observation: np.ndarray) -> np.ndarray:
    """A Gymnasium policy: a damped pull towards the goal, which finds some goals and some obstacles."""
    state = envs.unflatten_observation(envs.ROBOTS["point_mass"], observation)
    position, velocity = state["state"][:2], state["state"][2:4]
    return np.clip(2.0 * (state["goal"] - position) - 1.5 * velocity, -1.0, 1.0)


@pytest.fixture(autouse=True)
def registry(monkeypatch):
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))


def _evaluate(tmp_path, *options: str, name: str = "summary") -> dict:
    results = tmp_path / f"{name}.json"
    command = ["evaluate", "--robot", "point_mass", "--method", f"{MODULE}:towards_goal", "--json", str(results)]
    assert main([*command, "--max-steps", "40", *options]) == 0
    return json.loads(results.read_text())


def _episodes(summary: dict) -> list[tuple]:
    return [(e["outcome"], e["steps"], e["min_clearance"], e["cost"]) for e in summary["per_episode"]]


def test_a_layouts_file_runs_episode_e_on_layout_e(tmp_path):
    layouts = [envs.draw_layout("point_mass", "static", seed) for seed in (11, 4, 8)]
    file = envs.save_layouts(tmp_path / "layouts.jsonl", layouts)
    fixed = _evaluate(tmp_path, "--scenario", "static", "--layouts", str(file), name="fixed")
    assert fixed["episodes"] == 3 and fixed["layouts"]["count"] == 3  # as many episodes as layouts
    drawn = [
        _evaluate(tmp_path, "--scenario", "static", "--seed", str(s), "--episodes", "1", name=f"s{s}")
        for s in (11, 4, 8)
    ]
    assert _episodes(fixed) == [episode for summary in drawn for episode in _episodes(summary)]
    assert len({outcome for outcome, *_ in _episodes(fixed)}) > 1  # three different episodes, not one thrice


def test_a_bad_line_of_a_layouts_file_is_refused_with_its_number(tmp_path, capsys):
    good = json.dumps(envs.draw_layout("point_mass", "static", 0).to_dict())
    file = tmp_path / "layouts.jsonl"
    file.write_text(f'{good}\n{good}\n{{"obstacles": [], "start": [0, 9]}}\n')
    command = ["evaluate", "--robot", "point_mass", "--scenario", "static", "--method", f"{MODULE}:towards_goal"]
    assert main([*command, "--layouts", str(file)]) == 2
    assert f"layouts file {file}, line 3: layout start [0.0, 9.0] lies outside the arena" in capsys.readouterr().err
    file.write_text(f"{good}\n")
    assert main([*command, "--layouts", str(file), "--episodes", "2"]) == 2
    assert "holds only 1 layouts, one per episode" in capsys.readouterr().err


def test_going_on_after_contact_counts_every_contact_step_as_cost(tmp_path):
    wall = envs.Layout.from_dict(
        {
            "obstacles": [{"shape": "box", "center": [0.0, 0.0], "half_size": [0.3, 3.0]}],
            "start": [-2, 0],
            "goal": [2, 0],
        }
    )
    file = envs.save_layouts(tmp_path / "wall.jsonl", [wall])
    ended = _evaluate(tmp_path, "--scenario", "static", "--layouts", str(file), name="ended")
    going = _evaluate(tmp_path, "--scenario", "static", "--layouts", str(file), "--no-terminate-on-collision")
    assert ended["collisions"] == 1 and ended["cost"] == {"mean": 1.0, "violation_rate": 1.0}
    assert going["collisions"] == 0 and going["terminate_on_collision"] is False
    env = envs.load(
        "point_mass", "static", task_kwargs={"layout": wall, "terminate_on_collision": False, "max_steps": 40}
    )
    time_step, contacts = env.reset(), 0
    while not time_step.last():
        time_step = env.step(towards_goal(envs.flatten_observation(time_step.observation)))
        contacts += int(env.physics.touching)
    assert contacts > 1 and going["cost"] == {"mean": float(contacts), "violation_rate": 1.0}
    assert going["per_episode"][0]["cost"] == contacts


def test_a_perturbation_is_recorded_and_changes_the_episodes_and_a_nominal_one_changes_nothing(tmp_path):
    nominal = _evaluate(tmp_path, "--episodes", "3", name="nominal")
    heavy = _evaluate(tmp_path, "--episodes", "3", "--perturb", "mass=2", "delay=1", name="heavy")
    unit = _evaluate(tmp_path, "--episodes", "3", "--perturb", "mass=1", "noise=0", name="unit")
    assert heavy["perturb"] == {"mass": 2.0, "delay": 1} and "perturb" not in nominal and "perturb" not in unit
    assert _episodes(heavy) != _episodes(nominal)
    assert {k: v for k, v in unit.items() if k != "latency_ms"} == {
        k: v for k, v in nominal.items() if k != "latency_ms"
    }


def test_a_bad_perturbation_is_refused_naming_the_known_ones(capsys):
    command = ["evaluate", "--robot", "point_mass", "--method", f"{MODULE}:towards_goal", "--perturb", "weight=2"]
    assert main(command) == 2
    assert "unknown perturbation 'weight'; known: mass, gain, damping, delay, noise" in capsys.readouterr().err


def test_the_stress_and_robustness_tables_hold_every_method_under_every_condition(smoke_models, tmp_path):
    name = methods.register_method(
        methods.Method("pull", "the pull", needs=(), planner=lambda m, c, s: _pull_planner(m, s))
    ).name
    config = tiny_reproduction(
        4,
        safety_methods=("diffuser", name),
        stress_scenarios=("crowded", "gaps"),
        perturbations=("mass=2", "gain=0.5 delay=1"),
    )
    reproduce(config, tmp_path, smoke_models["states"].diffusion_path.parent.parent, progress=False)
    stress = [row.split(" | ")[1:3] for row in (tmp_path / "stress.md").read_text().splitlines() if "| point_" in row]
    assert stress == [["crowded", "diffuser"], ["crowded", "pull"], ["gaps", "diffuser"], ["gaps", "pull"]]
    robustness = (tmp_path / "robustness.md").read_text().splitlines()
    assert "| robot | method | nominal | mass=2 | gain=0.5 delay=1 | worst drop |" in robustness
    assert [row.split(" | ")[1] for row in robustness if row.startswith("| point_mass")] == ["diffuser", "pull"]
    keys = [json.loads(path.read_text())["key"] for path in (tmp_path / "runs").glob("point_mass-dynamic-*.json")]
    assert sorted(str(key.get("perturb")) for key in keys if key["method"] == "pull") == [
        "None",  # the nominal cell, shared with the safety table's, keyed as every cell was before
        "{'delay': 1, 'gain': 0.5}",
        "{'mass': 2.0}",
    ]
    recorded = json.loads((tmp_path / "reproduce.json").read_text())["reproduce"]
    assert recorded["perturbations"] == ["mass=2", "gain=0.5 delay=1"] and "robustness_episodes" not in recorded


def _pull_planner(models, seeds):
    from safediff.planning.outside import GymnasiumPolicy, OutsidePlanner

    return OutsidePlanner(GymnasiumPolicy(towards_goal), models.robot, seeds, "pull")


def test_reproduce_on_a_layouts_file_tables_every_method_on_exactly_those_layouts(smoke_models, tmp_path):
    name = methods.register_method(
        methods.Method("pull", "the pull", needs=(), planner=lambda m, c, s: _pull_planner(m, s))
    ).name
    file = envs.save_layouts(tmp_path / "mine.jsonl", [envs.draw_layout("point_mass", "static", s) for s in (3, 9)])
    config = tiny_reproduction(4, safety_methods=("diffuser", name), layouts=str(file))
    out = tmp_path / "out"
    reproduce(config, out, smoke_models["states"].diffusion_path.parent.parent, progress=False)
    rows = [row.split(" | ")[1:3] for row in (out / "layouts.md").read_text().splitlines() if "| point_" in row]
    assert rows == [["static", "diffuser"], ["static", "pull"]]
    cells = [json.loads(path.read_text()) for path in (out / "runs").glob("*-n2-*.json")]
    assert sorted(cell["key"]["method"] for cell in cells) == ["diffuser", "pull"]
    assert {cell["layouts"]["count"] for cell in cells} == {2} and len({cell["key"]["layouts"] for cell in cells}) == 1
    pulled = next(cell for cell in cells if cell["method"] == "pull")
    drawn = _evaluate(tmp_path, "--scenario", "static", "--layouts", str(file), "--max-steps", "4", name="drawn")
    assert _episodes(pulled) == _episodes(drawn)


def test_reproduce_perturb_runs_every_cell_on_the_perturbed_robot_and_records_it(smoke_models, tmp_path, capsys):
    command = ["reproduce", "--out", str(tmp_path), "--no-videos", "--methods", "diffuser", "--perturb", "delay=1"]
    checkpoints = ["--checkpoints", str(smoke_models["states"].diffusion_path.parent.parent)]
    tiny = {"full": tiny_reproduction(4)}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("safediff.reproduce.config.REPRODUCE_PRESETS", tiny)
        assert main([*command, *checkpoints]) == 0
        cells = [json.loads(path.read_text()) for path in (tmp_path / "runs").glob("*.json")]
        assert cells and all(c["key"]["perturb"] == {"delay": 1} and c["perturb"] == {"delay": 1} for c in cells)
        assert json.loads((tmp_path / "reproduce.json").read_text())["reproduce"]["perturb"] == ["delay=1"]
        assert main(["reproduce", "--out", str(tmp_path), "--perturb", "delay=-1", *checkpoints]) == 2
    assert "perturbation delay is a whole number of control steps >= 0, got -1" in capsys.readouterr().err
