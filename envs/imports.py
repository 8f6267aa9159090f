"""Code from outside the package, found where its user keeps it: the one loader of `module:ATTRIBUTE`
references and of installed packages' entry points, for robots, scenarios, planners and policies alike.

`lazy_attributes` gives a package names that are imported at their first use (PEP 562), so that its
light parts (a registry, settings) import at once and its heavy ones (dm_control, torch) when used.

A reference `module:ATTRIBUTE` is imported from the working folder first, then from wherever Python looks
(`sys.path`): `safediff` as an installed console script does not search the working folder by itself.
An entry point that fails to load is skipped with a warning naming it, so one broken package does not
break every other.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import sys
import warnings
from typing import Any, Callable, TypeVar

Loaded = TypeVar("Loaded")


def lazy_attributes(package: str, homes: dict[str, str]) -> Callable[[str], Any]:
    """A module `__getattr__` for `package` that imports each name of `homes` (name -> its module, relative
    to the package) at its first use and keeps it."""

    def __getattr__(name: str) -> Any:
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{homes[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__


def is_reference(name: str) -> bool:
    """Whether `name` is a `module:ATTRIBUTE` reference rather than a registered name."""
    return ":" in name


def import_object(reference: str, what: str, known: str = "") -> Any:
    """The object that `reference`, `module:ATTRIBUTE`, names. Errors say what it was to be (`what`, e.g.
    "method") and end with `known` (what is registered instead)."""
    module_name, _, attribute = reference.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"{what} {reference!r}: a reference is module:ATTRIBUTE, both parts given{known}")
    working_folder = os.getcwd()
    if "" not in sys.path and working_folder not in sys.path:
        sys.path.insert(0, working_folder)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        raise ValueError(
            f"{what} {reference!r}: cannot import module {module_name!r} ({error}); run from the folder that holds "
            f"it, put that folder on PYTHONPATH, or install it{known}"
        ) from None
    if not hasattr(module, attribute):
        public = sorted(name for name in vars(module) if not name.startswith("_"))
        raise ValueError(
            f"{what} {reference!r}: module {module_name!r} has no attribute {attribute!r}; it has {public}{known}"
        )
    return getattr(module, attribute)


def load_entry_points(
    group: str, load: Callable[[importlib.metadata.EntryPoint], Loaded], warning: type[Warning]
) -> list[Loaded]:
    """`load(entry)` of every installed entry point of `group`. One that fails is skipped with a `warning`
    naming it and the error; one whose module is partway through its own import (it imported us first)
    is left to register itself."""
    loaded = []
    for entry in importlib.metadata.entry_points(group=group):
        if _being_imported(entry.module):
            continue
        try:
            loaded.append(load(entry))
        except Exception as error:  # an installed package's fault must not break the package's own names
            warnings.warn(
                f"skipped {entry.name!r}, the entry point '{entry.name} = {entry.value}' of group {group!r}: "
                f"{type(error).__name__}: {error}",
                warning,
                stacklevel=3,
            )
    return loaded


def entry_point_names(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    """The installed entry points of `group` by name, none of them loaded."""
    return {entry.name: entry for entry in importlib.metadata.entry_points(group=group)}


def _being_imported(module: str) -> bool:
    """Whether `module` or a package above it is partway through its import."""
    parts = module.split(".")
    return any(
        getattr(getattr(sys.modules.get(".".join(parts[:end])), "__spec__", None), "_initializing", False)
        for end in range(1, len(parts) + 1)
    )
