"""Every planner setting is an option of each command that plans, derived here from the settings
dataclasses: a setting added to them without an option fails these tests."""

from dataclasses import asdict

import pytest

from safediff import cli, commands
from safediff.planning import PlannerConfig

# Commands that plan, with their required arguments and whether they choose one method.
PLANNING_COMMANDS = {"evaluate": (["--robot", "point_mass"], True), "reproduce": ([], False), "demo": ([], False)}
# a text setting's non-default value (a new one: add it)
OTHER_TEXT = {
    "method": "cbf",
    "selection": "unmoved",
    "ranking": "cost-to-go",
    "goal_obstacles": "shrunk",
    "guide_by": "cost-to-go",
    "sampler": "ddim",
    "ddim_guide": "input",
    "aim": "waypoint",
}


def _flat(config: PlannerConfig) -> dict:
    """Every setting by the flat name records give it (a method's own settings are nested in the config)."""
    return {
        name: value
        for group, value in asdict(config).items()
        for name, value in (value.items() if isinstance(value, dict) else [(group, value)])
    }


def _other(name: str, value):
    """A valid value of this setting other than its default."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value / 2
    return OTHER_TEXT[name]


def _argument(name: str, value) -> list[str]:
    option = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return [option if value else "--no-" + option[2:]]
    return [option, str(value)]


def _settings(command: str) -> dict:
    settings = _flat(PlannerConfig())
    if not PLANNING_COMMANDS[command][1]:
        del settings["method"]  # reproduce and demo run several methods, chosen by their own options
    return settings


@pytest.mark.parametrize("command", PLANNING_COMMANDS)
def test_help_lists_every_planner_setting(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    shown = capsys.readouterr().out
    missing = [name for name in _settings(command) if f"--{name.replace('_', '-')} " not in shown.replace(",", " ")]
    assert not missing
    for group in ("planner:", "feasible:", "cbf:", "mpc:"):
        assert f"\n{group}\n" in shown


@pytest.mark.parametrize("command", PLANNING_COMMANDS)
def test_every_planner_setting_given_on_the_command_line_reaches_the_config(command):
    changed = {name: _other(name, value) for name, value in _settings(command).items()}
    required, _ = PLANNING_COMMANDS[command]
    argv = [command, *required, *(word for name, value in changed.items() for word in _argument(name, value))]
    config = commands._planner_config(cli.build_parser().parse_args(argv))
    assert _flat(config) == {**_flat(PlannerConfig()), **changed}
    defaults = commands._planner_config(cli.build_parser().parse_args([command, *required]))
    assert defaults == PlannerConfig()


def test_the_options_that_were_there_keep_their_names():
    argv = ["evaluate", "--robot", "point_mass", "--method", "feasible", "--scale", "30", "--batch", "4"]
    argv += ["--warm-start", "0", "--guide-steps", "2", "--selection", "unmoved"]
    config = commands._planner_config(cli.build_parser().parse_args(argv))
    assert config == PlannerConfig(
        method="feasible", scale=30.0, batch=4, warm_start=0, guide_steps=2, selection="unmoved"
    )
