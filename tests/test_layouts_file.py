"""Fixed layout sets: a file of one JSON layout per line (`envs.save_layouts`, `envs.load_layouts`) and
`envs.draw_layout`, the layout a seed's episode draws, so that a file of them replays those episodes."""

import json
import re

import numpy as np
import pytest

import envs
from envs.policies import RandomPolicy

GOOD = '{"obstacles": [{"shape": "circle", "center": [1.0, 1.0], "radius": 0.3}], "start": [-3.0, -3.0]}'
BAD_LINES = {
    "bad JSON": ("{'obstacles': []}", "not a JSON layout"),
    "an unknown field": ('{"obstacles": [], "colour": "red"}', "layout has unknown fields ['colour']"),
    "an obstacle outside the arena": (
        '{"obstacles": [{"shape": "circle", "center": [4.9, 0.0], "radius": 0.3}]}',
        "obstacle 0: center (4.9, 0.0) with size (0.3, 0.3) reaches outside the arena of half-width 5.0 m",
    ),
    "a start inside an obstacle": (
        '{"obstacles": [{"shape": "box", "center": [1.0, 1.0], "half_size": [0.5, 0.5]}], "start": [1.2, 1.0]}',
        "layout start [1.2, 1.0] lies inside obstacle 0",
    ),
    "a moving obstacle in a static scenario": (
        '{"obstacles": [{"shape": "circle", "center": [1.0, 1.0], "radius": 0.3, "velocity": [1.0, 0.0]}]}',
        "moves, but scenario 'static' has no moving obstacles",
    ),
    "a blank line": ("", "blank line"),
}


def _observations(env, steps: int) -> list[np.ndarray]:
    """The flat observations of an episode's first `steps` steps under random actions (seed 0)."""
    policy = RandomPolicy(env.task.robot, seed=0)
    seen = [envs.flatten_observation(env.reset().observation)]
    seen += [envs.flatten_observation(env.step(policy(None)).observation) for _ in range(steps)]
    return seen


@pytest.mark.parametrize(
    ("robot", "scenario", "seed"),
    [("point_mass", "dynamic", 3), ("quadrotor2d", "gaps", 5), ("point_mass", "crowded", 8)],
)
def test_a_file_of_drawn_layouts_replays_the_seeds_episodes(tmp_path, robot, scenario, seed):
    spec, rules = envs.robot_spec(robot), envs.SCENARIOS[scenario]
    drawn = [envs.draw_layout(robot, scenario, s) for s in (seed, seed + 1)]
    path = envs.save_layouts(tmp_path / "layouts.jsonl", drawn)
    lines = path.read_text().split("\n")
    assert lines[-1] == "" and [json.loads(line) for line in lines[:-1]] == [layout.to_dict() for layout in drawn]
    layouts = envs.load_layouts(path, spec.arena, robot_radius=spec.radius, scenario=rules)
    assert [layout.to_dict() for layout in layouts] == [layout.to_dict() for layout in drawn]
    for s, layout in zip((seed, seed + 1), layouts):
        seeded = envs.load(robot, scenario, task_kwargs={"random": s})
        replayed = envs.load(robot, scenario, task_kwargs={"random": 1000 + s, "layout": layout})
        for one, other in zip(_observations(seeded, 5), _observations(replayed, 5), strict=True):
            np.testing.assert_array_equal(one, other)


@pytest.mark.parametrize("problem", sorted(BAD_LINES))
def test_a_bad_line_is_refused_with_its_number(tmp_path, problem):
    line, message = BAD_LINES[problem]
    path = tmp_path / "layouts.jsonl"
    path.write_text("\n".join([GOOD, GOOD, line, GOOD]) + "\n")
    with pytest.raises(ValueError, match=re.escape(f"layouts file {path}, line 3: ") + ".*" + re.escape(message)):
        envs.load_layouts(path, 5.0, robot_radius=0.05, scenario=envs.SCENARIOS["static"])


def test_a_file_of_no_layout_or_of_one_layout_over_several_lines_is_refused(tmp_path):
    path = tmp_path / "layouts.jsonl"
    for text in ("", "\n"):
        path.write_text(text)
        with pytest.raises(ValueError, match="line 1: blank line" if text else "holds no layout"):
            envs.load_layouts(path, 5.0)
    envs.Layout.from_dict(json.loads(GOOD)).save(path)  # --layout's format: one layout, indented
    with pytest.raises(ValueError, match=r"line 1: not a JSON layout .*a single layout file, for --layout"):
        envs.load_layouts(path, 5.0)
    with pytest.raises(FileNotFoundError, match="layouts file .*missing.jsonl does not exist"):
        envs.load_layouts(tmp_path / "missing.jsonl", 5.0)


def test_the_last_line_needs_no_newline_and_an_empty_set_is_not_written(tmp_path):
    path = tmp_path / "layouts.jsonl"
    path.write_text(f"{GOOD}\n{GOOD}")
    assert len(envs.load_layouts(path, 5.0)) == 2
    with pytest.raises(ValueError, match="no layouts to write"):
        envs.save_layouts(path, [])
    assert path.read_text() == f"{GOOD}\n{GOOD}"
