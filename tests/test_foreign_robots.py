"""Robots defined by the tests from MJCF as other projects write it (tests/robots.py): a wheeled
ground robot on a free joint, a robot driven through tendons, a file with its own floor, defaults
and sensors. Each registers from its file unmodified, passes both conformance suites, and goes
through the whole pipeline on the smoke preset through the command line, given as module:ATTRIBUTE
as a user gives a robot of their own: collected, every model the `feasible` method needs trained,
evaluated with `feasible` and with the MuJoCo oracle."""

import json
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

import envs
from robots import ROBOTS
from safediff.cli import main
from safediff.planning.methods import get_method
from test_conformance import check_conformance

# The robot's module as a user writes it, beside the robot's file: the spec for that file.
MODULE = """
from pathlib import Path

from robots import ROBOTS

SPEC = ROBOTS[{key!r}].spec_at(Path(__file__).parent / {file!r}, {name!r})
"""
TRAJECTORIES = 40  # kept trajectories: enough for a held-out split and every model's batches
CHEAP = {"feasible": [], "oracle": ["--oracle-samples", "16", "--oracle-horizon", "0.5"]}  # each method's smallest


@dataclass(frozen=True)
class Foreign:
    """A robot defined by a test, registered as the CLI registers it, from module:ATTRIBUTE."""

    spec: envs.RobotSpec
    reference: str  # what --robot is given
    file: Path  # its MJCF file, as the test wrote it; its module lies beside it
    xml: str  # what the test wrote there


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def foreign(request, tmp_path_factory) -> Foreign:
    """The robot's file and module written to a folder of their own, and the robot registered from there."""
    key, robot = request.param, ROBOTS[request.param]
    folder = tmp_path_factory.mktemp(key)
    name = f"cli_{key}"
    (folder / robot.file).write_text(robot.xml)
    (folder / f"{name}_robot.py").write_text(textwrap.dedent(MODULE.format(key=key, file=robot.file, name=name)))
    reference = f"{name}_robot:SPEC"
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)  # the CLI imports the module from the working directory
        return Foreign(envs.robot_spec(reference), reference, folder / robot.file, robot.xml)


@pytest.fixture(scope="module")
def checkpoints(foreign) -> Path:
    """`safediff collect` and `safediff train` of every model `feasible` needs, once per robot."""
    data, checkpoints = foreign.file.with_name("data.npz"), foreign.file.with_name("checkpoints")
    smoke = ["--robot", foreign.reference, "--preset", "smoke"]
    assert main(["collect", *smoke, "--trajectories", str(TRAJECTORIES), "--out", str(data)]) == 0
    for model in get_method("feasible").needs:  # kinds, as `train` spells them
        assert main(["train", model, *smoke, "--data", str(data), "--out", str(checkpoints)]) == 0
    return checkpoints


def test_a_robot_registers_from_its_file_unmodified(foreign):
    assert foreign.spec.scene == foreign.file.resolve() and foreign.file.read_bytes() == foreign.xml.encode()
    assert envs.robot_spec(foreign.reference) is foreign.spec  # the module imported again: the same robot


def test_a_robot_passes_the_conformance_suites_in_every_scenario(foreign):
    check_conformance(foreign.spec.name)


@pytest.mark.parametrize("method", CHEAP)
def test_the_cli_evaluates_a_robot_defined_by_a_test(foreign, checkpoints, method, tmp_path, capsys):
    out = tmp_path / "result.json"
    evaluate = ["evaluate", "--robot", foreign.reference, "--scenario", "static", "--method", method]
    evaluate += ["--episodes", "2", "--batch", "2", "--max-steps", "5", *CHEAP[method]]
    assert main([*evaluate, "--models", str(checkpoints), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["robot"] == foreign.spec.name and result["scenario"] == "static" and result["method"] == method
    outcomes = [episode["outcome"] for episode in result["per_episode"]]
    assert len(outcomes) == result["episodes"] == 2 and set(outcomes) <= {o.value for o in envs.Outcome}
    assert f"{foreign.spec.name} static {method}" in capsys.readouterr().out
    if method == "oracle":  # its plans are MuJoCo's own steps of the episode: where the robot goes (measured 0.0 m)
        assert result["tracking_error_m"]["max"] < 1e-6
