"""The planner's settings (`safediff.planning.config`): the ones every method shares in
`PlannerConfig`, each method's own in a dataclass of its module, all named as records name them."""

import math

import pytest

from safediff.evaluation.records import recorded_settings
from safediff.planning import BarrierSettings, FeasibleSettings, MPCSettings, PlannerConfig, get_method


def test_a_methods_own_settings_are_set_by_the_names_records_give_them():
    config = PlannerConfig().with_settings(method="mppi", samples=64, barrier_rate=1, evade_steps=3, scale=10)
    assert (config.method, config.scale, config.mpc.samples, config.feasible.evade_steps) == ("mppi", 10.0, 64, 3)
    assert config.cbf == BarrierSettings(barrier_rate=1.0) and isinstance(config.cbf.barrier_rate, float)
    assert config.mpc.noise_hold == MPCSettings().noise_hold  # the others keep their defaults


def test_a_record_of_a_run_gives_back_its_configuration():
    """What a results file holds (flat, as recorded) is read back into the same settings."""
    config = PlannerConfig(
        method="cbf",
        batch=4,
        feasible=FeasibleSettings(feasible_passes=2),
        cbf=BarrierSettings(barrier_rate=0.5),
        mpc=MPCSettings(temperature=0.1),
        selection="unmoved",
    )
    assert PlannerConfig().with_settings(**recorded_settings(config)) == config


def test_an_unknown_setting_is_refused_naming_the_settings():
    with pytest.raises(ValueError, match=r"unknown planner settings \['sample'\]; the settings are \[.*'samples'"):
        PlannerConfig().with_settings(sample=64)


@pytest.mark.parametrize(
    "config, error",
    [
        (PlannerConfig(feasible=FeasibleSettings(feasible_levels=0)), r"feasible_levels must be in \[1, 20\], got 0"),
        (PlannerConfig(cbf=BarrierSettings(barrier_rate=0)), r"barrier_rate must be a finite number in \(0, 1\]"),
        (PlannerConfig(mpc=MPCSettings(temperature=math.nan)), "temperature must be a finite number > 0, got nan"),
        (PlannerConfig(mpc=MPCSettings(samples=1)), r"samples must be in \[2, 65536\], got 1"),
        (PlannerConfig(margin=-0.1), "margin must be a finite number >= 0"),
    ],
)
def test_every_methods_settings_are_checked_with_the_shared_ones(config, error):
    with pytest.raises(ValueError, match=error):
        config.check(20)


def test_each_method_names_its_own_settings():
    config = PlannerConfig()
    owned = {name: get_method(name).settings for name in ("feasible", "cbf", "mppi", "oracle", "projection")}
    assert owned == {"feasible": "feasible", "cbf": "cbf", "mppi": "mpc", "oracle": "oracle", "projection": None}
    assert isinstance(config.feasible, FeasibleSettings) and isinstance(config.mpc, MPCSettings)
