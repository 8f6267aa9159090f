"""Training's refusals: another run's model is kept unless asked to replace it, and a dataset of
another robot is refused before anything is written."""

import pytest

import envs
from safediff.cli import main
from safediff.config import MODEL_KINDS, preset
from safediff.data.dataset import Dataset
from safediff.training.trainer import OBJECTIVES, train

SMOKE = preset("smoke")


def test_training_refuses_to_replace_another_runs_model_without_overwrite(data_file, tmp_path):
    folder = tmp_path / "models"
    args = [
        "train",
        "inverse-dynamics",
        "--robot",
        "point_mass",
        "--preset",
        "smoke",
        "--data",
        str(data_file),
        "--out",
        str(folder),
    ]
    assert main(args) == 0
    committed = (folder / "inverse-dynamics.pt").read_bytes()
    assert main(args) == 2
    assert (folder / "inverse-dynamics.pt").read_bytes() == committed
    assert main([*args, "--steps", "20", "--overwrite"]) == 0
    assert (folder / "inverse-dynamics.pt").read_bytes() != committed


def test_a_dataset_of_another_robot_is_refused_by_training(data_file, tmp_path):
    with pytest.raises(ValueError, match="is for robot 'point_mass', not 'quadrotor2d'"):
        train("value", envs.ROBOTS["quadrotor2d"], SMOKE, Dataset.load(data_file), tmp_path, progress=False)
    assert not any(tmp_path.iterdir())


def test_every_model_kind_the_presets_and_cli_offer_has_one_objective():
    """The presets' training settings and `safediff train`'s choices are by MODEL_KINDS (config.py,
    below training); training is by OBJECTIVES: a kind added to one alone is caught here."""
    assert tuple(OBJECTIVES) == MODEL_KINDS
