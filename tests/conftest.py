"""Fixtures shared by the tests."""

import pytest

import envs
from safediff.config import preset
from safediff.data import collect
from safediff.checkpoint import Models
from safediff.train import train


@pytest.fixture(params=sorted(envs.ROBOTS))
def robot_name(request) -> str:
    return request.param


@pytest.fixture(scope="session")
def smoke_models(tmp_path_factory) -> dict[str, Models]:
    """Point-mass models of every kind trained for seconds (the `smoke` preset), by trajectory kind,
    with the forward dynamics model loaded."""
    smoke = preset("smoke")
    folder = tmp_path_factory.mktemp("checkpoints") / "point_mass"
    robot = envs.ROBOTS["point_mass"]
    dataset = collect(robot, smoke.data, smoke.horizon(robot.name), seed=0, progress=False)
    for kind, trajectory in (("diffusion", "states"), ("diffusion", "states-actions"), ("value", None), ("inverse-dynamics", None), ("dynamics", None)):
        train(kind, robot, smoke, dataset, folder, trajectory=trajectory, progress=False)
    return {trajectory: Models.load(folder, "point_mass", trajectory, dynamics=True) for trajectory in ("states", "states-actions")}
