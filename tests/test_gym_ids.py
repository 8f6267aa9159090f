"""Gymnasium ids of every robot in a fresh interpreter, `gymnasium.make("envs:safediff/...")`, for
the built-in robots and for those of installed plugins (a `safediff.robots` entry point in a
dist-info folder on the path: an installed package, as importlib.metadata sees one)."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

PLAIN = """
from dataclasses import replace

import envs.point_mass

SPEC = replace(envs.point_mass.SPEC, name="omni_disc", title="OmniDisc")
"""
SELF_REGISTERING = """
from dataclasses import replace

import envs

SPEC = envs.register(replace(envs.point_mass.SPEC, name="self_disc", title="SelfDisc"))
"""
BROKEN = """
raise RuntimeError("the plugin's own bug")
"""
# Run in a fresh interpreter: what warnings `import envs` gave (by Gymnasium's module:id), then a make, reset and step.
SCRIPT = """
import json, sys, warnings
import gymnasium
import numpy as np

assert "envs" not in sys.modules
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    {first}
    made = {{}}
    for gym_id in {ids!r}:
        env = gymnasium.make("envs:" + gym_id)
        observation, _ = env.reset(seed=0)
        step = env.step(np.zeros(env.action_space.shape))
        made[gym_id] = [observation.shape[0], step[0].shape[0], step[1]]
import envs

print(json.dumps({{
    "made": made,
    "gym_ids": envs.gym_ids(),
    "warnings": [f"{{w.category.__name__}}: {{w.message}}" for w in caught if w.category.__name__ == "PluginWarning"],
    "torch": "torch" in sys.modules,
}}))
"""


def _install(site, distribution: str, modules: dict[str, str], entry_points: dict[str, str]) -> None:
    """A package as pip leaves it in site-packages: its modules and a dist-info folder with entry points."""
    for name, text in modules.items():
        (site / f"{name}.py").write_text(textwrap.dedent(text))
    info = site / f"{distribution}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1\n")
    lines = "".join(f"{name} = {value}\n" for name, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[safediff.robots]\n{lines}")


@pytest.fixture(scope="module")
def plugins(tmp_path_factory):
    site = tmp_path_factory.mktemp("site-packages")
    _install(site, "omni_disc", {"omni_disc": PLAIN}, {"omni_disc": "omni_disc:SPEC"})
    _install(site, "self_disc", {"self_disc": SELF_REGISTERING}, {"self_disc": "self_disc:SPEC"})
    return site


@pytest.fixture(scope="module")
def broken_plugin(tmp_path_factory):
    site = tmp_path_factory.mktemp("site-packages")
    _install(site, "broken_robot", {"broken_robot": BROKEN}, {"broken_robot": "broken_robot:SPEC"})
    return site


def _fresh(sites, ids, first: str = "pass") -> dict:
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, sites))}
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(ids=ids, first=first)],
        capture_output=True,
        text=True,
        env=environment,
        cwd=sites[0],
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_built_in_and_installed_plugin_robots_are_gymnasium_ids_in_a_fresh_interpreter(plugins):
    ids = ["safediff/PointMass-Dynamic-v0", "safediff/OmniDisc-Dynamic-v0", "safediff/SelfDisc-Static-v0"]
    result = _fresh([plugins], ids)
    assert result["warnings"] == []
    assert set(result["made"]) == set(ids)
    for size, size_after_step, reward in result["made"].values():
        assert size == size_after_step == 4 + 2 + 8 * 16 and reward <= 0
    assert {
        f"safediff/{title}-{scenario}-v0"
        for title in ("OmniDisc", "SelfDisc")
        for scenario in ("Empty", "Static", "Dynamic")
    } <= set(result["gym_ids"])
    assert not result["torch"]


def test_a_broken_plugin_is_skipped_with_a_warning_and_the_others_still_register(plugins, broken_plugin):
    result = _fresh([broken_plugin, plugins], ["safediff/PointMass-Empty-v0", "safediff/OmniDisc-Empty-v0"])
    assert len(result["made"]) == 2
    [warning] = result["warnings"]
    assert "'broken_robot'" in warning and "broken_robot = broken_robot:SPEC" in warning
    assert "RuntimeError: the plugin's own bug" in warning
    assert not any("Broken" in gym_id for gym_id in result["gym_ids"])


def test_a_plugin_imported_before_envs_registers_without_a_warning(plugins):
    """The plugin's module imports envs, which then finds that plugin's module half imported."""
    result = _fresh(
        [plugins], ["safediff/SelfDisc-Dynamic-v0", "safediff/OmniDisc-Dynamic-v0"], first="import self_disc"
    )
    assert result["warnings"] == [] and len(result["made"]) == 2
