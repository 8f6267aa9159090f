"""Which planner settings a record of a run holds, and which name a results cell.

An evaluation's summary records its settings (`recorded_settings`); a results cell
(`safediff.reproduce.cache`) is found again by a key of the settings that change its numbers
(`settings_key`). The committed cells were written under the rules below, so these rules are part
of their file names: a change here renames (and so reruns) them. The planner's configuration
(`safediff.planning.PlannerConfig`) knows nothing of this: it is a plain set of settings, and a
setting with no rule here enters every cell's key, so a new setting can never make two cells
with other numbers share a file.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass
from typing import Any

from safediff.planning import PlannerConfig
from safediff.planning.settings import SamplerSettings


@dataclass(frozen=True)
class SettingRule:
    """How one setting enters a cell's key.

    `read_by`: the methods (of `KEYED_METHODS`) that read it; it enters only their cells' keys.
    `added`: added after results were written, `before` (default: its default) doing what the
    planner did before it: it is recorded, and enters a key, only away from `before`, so older
    cells keep their names. `read_with`: (setting, values) where it is read only when that other
    setting has one of those values (the DDIM sampler's settings); it is recorded only then, and then always."""

    read_by: tuple[str, ...] | None = None  # None: every method
    added: bool = False
    before: Any = None
    read_with: tuple[str, tuple[Any, ...]] | None = None


_MPC = ("mppi", "oracle")
_DIFFUSION = ("projection", "diffuser", "cbf", "feasible")  # the methods that denoise and select plans
SETTING_RULES: dict[str, SettingRule] = {
    "feasible_levels": SettingRule(read_by=("feasible",)),
    "evade_steps": SettingRule(read_by=("feasible",)),
    "feasible_passes": SettingRule(read_by=("feasible",)),
    "escape_samples": SettingRule(read_by=("feasible",), added=True),
    "contact_fallback": SettingRule(read_by=("feasible",), added=True),
    "warm_from_chosen": SettingRule(read_by=_DIFFUSION, added=True),
    "barrier_rate": SettingRule(read_by=("cbf",)),
    "samples": SettingRule(read_by=("mppi",)),
    "mpc_iterations": SettingRule(read_by=_MPC),
    "temperature": SettingRule(read_by=_MPC),
    "exploration": SettingRule(read_by=_MPC),
    "noise_hold": SettingRule(read_by=_MPC),
    "oracle_samples": SettingRule(read_by=("oracle",)),
    "oracle_horizon": SettingRule(read_by=("oracle",)),
    "field_edge": SettingRule(read_by=("oracle",), added=True),
    "rollout_threads": SettingRule(read_by=()),  # the oracle's numbers do not depend on it
    "selection": SettingRule(added=True),
    "ranking": SettingRule(read_by=_DIFFUSION, added=True),
    "goal_obstacles": SettingRule(read_by=("oracle", *_DIFFUSION), added=True),
    "guide_by": SettingRule(read_by=_DIFFUSION, added=True),
    "aim": SettingRule(read_by=_DIFFUSION, added=True, before="goal"),  # resolved first, as the sampler
    "sampler": SettingRule(added=True, before="ddpm"),  # resolved first (`methods.with_method_defaults`)
    **{
        setting.name: SettingRule(read_with=("sampler", ("ddim", "distilled")))
        for setting in fields(SamplerSettings)
        if setting.name.startswith("ddim_")
    },
}
# The methods whose cells `read_by` describes; a method added later keys every setting: its
# cells are never found under settings it reads but its key leaves out.
KEYED_METHODS = ("projection", "diffuser", "cbf", "feasible", "mppi", "oracle")


def _settings(config: Any) -> dict[str, tuple[Any, Any]]:
    """Every setting by name, with its default, in declaration order; the settings of a nested
    settings dataclass are its owner's, so grouping settings does not change a key."""
    found: dict[str, tuple[Any, Any]] = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if is_dataclass(value):
            found |= _settings(value)
        else:
            found[f.name] = (value, f.default)
    return found


def recorded_settings(config: PlannerConfig) -> dict:
    """Every setting, less those added later at what the planner did before them and those not read
    under the others: what a record of a run holds."""
    settings = _settings(config)

    def recorded(name: str, value: Any, default: Any) -> bool:
        rule = SETTING_RULES.get(name, SettingRule())
        if rule.read_with is not None:
            other, needed = rule.read_with
            return settings[other][0] in needed
        # None: the method's own (the sampler), as before the setting existed
        return not (rule.added and value in (None, default if rule.before is None else rule.before))

    return {name: value for name, (value, default) in settings.items() if recorded(name, value, default)}


def settings_key(config: PlannerConfig) -> dict:
    """The settings that change a cell's numbers: those its method reads, as recorded."""

    def read(name: str) -> bool:
        methods = SETTING_RULES.get(name, SettingRule()).read_by
        return methods is None or config.method not in KEYED_METHODS or config.method in methods

    return {name: value for name, value in recorded_settings(config).items() if read(name)}
