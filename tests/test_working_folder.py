"""Outside code is found where its user keeps it: a planner, a robot and a scenario written in the
working folder, named `module:ATTRIBUTE`, are found by the `safediff` command as an installed console
script runs it (Python's isolated mode: no working folder on the path, no PYTHONPATH)."""

import json
import subprocess
import sys
import textwrap

import pytest

MODULES = {
    "goal_seeker.py": """
        import numpy as np


        def planner(flat_observation):
            '''A Gymnasium policy: full push along the first action coordinate.'''
            return np.ones(2)
        """,
    "my_robot.py": """
        from dataclasses import replace

        import envs

        SPEC = replace(envs.ROBOTS["point_mass"], name="disc_of_mine", title="DiscOfMine")
        """,
    "my_scenarios.py": """
        import envs

        SPARSE = envs.Scenario("sparse_of_mine", static_circles=2)
        """,
}


@pytest.mark.parametrize(
    ("robot", "scenario", "method"),
    [
        ("point_mass", "empty", "goal_seeker:planner"),
        ("my_robot:SPEC", "empty", "oracle"),
        ("point_mass", "my_scenarios:SPARSE", "oracle"),
    ],
    ids=["planner", "robot", "scenario"],
)
def test_a_planner_robot_or_scenario_in_the_working_folder_is_found_without_pythonpath(
    tmp_path, robot, scenario, method
):
    """Each alone, the others built in: the first outside reference is what must search the folder."""
    for name, text in MODULES.items():
        (tmp_path / name).write_text(textwrap.dedent(text))
    out = tmp_path / "summary.json"
    arguments = ["evaluate", "--robot", robot, "--scenario", scenario, "--method", method]
    arguments += ["--episodes", "2", "--max-steps", "3", "--oracle-samples", "8", "--json", str(out)]
    program = f"import sys; from safediff.cli import main; sys.exit(main({arguments!r}))"
    environment = {"PATH": "/usr/bin:/bin", "MUJOCO_GL": "disable"}  # no PYTHONPATH
    result = subprocess.run(
        [sys.executable, "-I", "-c", program],
        cwd=tmp_path,
        env=environment,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(out.read_text())
    names = {"my_robot:SPEC": "disc_of_mine", "my_scenarios:SPARSE": "sparse_of_mine", "goal_seeker:planner": "planner"}
    expected = tuple(names.get(given, given) for given in (robot, scenario, method))
    assert (summary["robot"], summary["scenario"], summary["method"]) == expected
    assert summary["episodes"] == 2
