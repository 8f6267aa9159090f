"""Fixtures shared by the tests. The worked example robot (examples/unicycle) is registered here,
as a user registers a robot of their own, so every test over all robots covers it too; the worked
example planner (examples/potential_field) is importable, as `--method module:ATTRIBUTE` reads it."""

import sys
from pathlib import Path

import pytest

import envs
from helpers import SHIPPED_ROBOTS
from safediff.config import preset
from safediff.data.dataset import collect
from safediff.models.checkpoint import Models
from safediff.training.trainer import train

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES / "unicycle"))
sys.path.insert(0, str(EXAMPLES / "potential_field"))  # the outside planner, as results/ names it (module:ATTRIBUTE)
import safediff_unicycle  # noqa: E402,F401  (registers the robot "unicycle")


@pytest.fixture(params=sorted(envs.ROBOTS))
def robot_name(request) -> str:
    """Every registered robot: the built-in ones and the example."""
    return request.param


@pytest.fixture(params=SHIPPED_ROBOTS)
def shipped_robot(request) -> str:
    return request.param


@pytest.fixture(scope="session")
def data_file(tmp_path_factory):
    """A point-mass dataset of the smoke preset, saved (test files that need a smaller one make their own)."""
    smoke = preset("smoke")
    path = tmp_path_factory.mktemp("data") / "point_mass.npz"
    return collect(
        envs.ROBOTS["point_mass"], smoke.data, smoke.horizon(envs.ROBOTS["point_mass"]), seed=0, progress=False
    ).save(path)


@pytest.fixture(scope="session")
def smoke_models(tmp_path_factory) -> dict[str, Models]:
    """Point-mass models of every kind trained for seconds (the `smoke` preset), by trajectory kind,
    with the forward dynamics model loaded (and the plans of states' distilled model)."""
    smoke = preset("smoke")
    folder = tmp_path_factory.mktemp("checkpoints") / "point_mass"
    robot = envs.ROBOTS["point_mass"]
    dataset = collect(robot, smoke.data, smoke.horizon(robot), seed=0, progress=False)
    for kind, trajectory in (
        ("diffusion", "states"),
        ("diffusion", "states-actions"),
        ("value", None),
        ("inverse-dynamics", None),
        ("dynamics", None),
        ("distilled", "states"),  # from the models above
    ):
        train(kind, robot, smoke, dataset, folder, trajectory=trajectory, progress=False)
    return {
        trajectory: Models.load(folder, "point_mass", trajectory, dynamics=True)
        for trajectory in ("states", "states-actions")
    }
