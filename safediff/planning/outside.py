"""Planners from outside the package, evaluated on the same protocol as the package's own.

A planner of yours implements `EpisodePlanner` (batched: `reset` with the episodes' robot and
seeds, `act` on the running episodes' observations) or is a plain Gymnasium policy, a callable
from the flat observation to the action (`GymnasiumPolicy` wraps it). It becomes a method of the
registry (`safediff.planning.methods`) in one of two ways, and from then on `safediff evaluate
--method`, `reproduce --methods` and their tables know it:

- an entry point of the group `safediff.methods` in any installed package (its name is the
  method's name, its object the planner or policy), found the first time methods are listed;
- `--method module:ATTRIBUTE` (`load_method`), the method named after the attribute (or the
  object's `name`).

The evaluation drives it through `OutsidePlanner`, which times each call, checks what it returns
and records its optional plans (`EpisodePlanner.plans`) for the tracking metric and the videos.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

import envs
from envs.observations import flatten_observation
from safediff.planning.base import PlanRecord, episode_observations
from safediff.planning.methods import METHODS, NAME, Method, get_method, registered, register_method

ENTRY_POINT_GROUP = "safediff.methods"


@runtime_checkable
class EpisodePlanner(Protocol):
    """What a planner from outside the package implements (docs/benchmark.md, "Your planner").

    Optionally it sets `plans` in `act`: an array (len(episodes), H, 2) of each running episode's
    planned positions, H >= 2, `plans[:, 0]` where the robot is; the tracking metric reads
    `plans[:, 1]`, and the videos draw them."""

    def reset(self, robot: envs.RobotSpec, seeds: Sequence[int]) -> None:
        """New episodes of `robot`: episode e has seed `seeds[e]`. Called once before the first `act`."""

    def act(self, observations: Sequence[Mapping[str, np.ndarray]], episodes: Sequence[int]) -> np.ndarray:
        """Actions (len(episodes), robot.action_dim) for the running `episodes` (indices into the seeds, in
        order), each observation the task's dictionary (`envs.NavigationTask.get_observation`)."""


class MethodWarning(UserWarning):
    """An installed `safediff.methods` entry point that could not be made a method: it was skipped."""


class GymnasiumPolicy:
    """Any Gymnasium policy, `policy(flat_observation) -> action`, as an `EpisodePlanner`: each running
    episode's observation flattened as `gymnasium.make(id)` gives it (`envs.flatten_observation`), one
    call per episode, so a model trained elsewhere runs unchanged. A stable-baselines3 model is
    `GymnasiumPolicy(lambda o: model.predict(o, deterministic=True)[0])`."""

    def __init__(self, policy: Callable[[np.ndarray], Any]):
        if not callable(policy):
            raise TypeError(f"a Gymnasium policy is a callable from the flat observation to the action, got {policy!r}")
        self.policy = policy

    def reset(self, robot: envs.RobotSpec, seeds: Sequence[int]) -> None:
        pass

    def act(self, observations: Sequence[Mapping[str, np.ndarray]], episodes: Sequence[int]) -> np.ndarray:
        return np.stack([np.asarray(self.policy(flatten_observation(o)), dtype=np.float64) for o in observations])


class OutsidePlanner:
    """An `EpisodePlanner` driven as the evaluation drives every planner (`safediff.planning.BatchPlanner`)."""

    def __init__(self, planner: EpisodePlanner, robot: envs.RobotSpec, seeds: Sequence[int], name: str):
        self.planner, self.robot, self.name, self.count = planner, robot, name, len(seeds)
        self.last: PlanRecord | None = None
        planner.reset(robot, list(seeds))

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        observations, episodes = episode_observations(self.robot, observations, episodes, self.count)
        started = time.perf_counter()
        actions = self.planner.act(observations, episodes)
        seconds = time.perf_counter() - started
        count, expected = len(episodes), (len(episodes), self.robot.action_dim)
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != expected or not np.all(np.isfinite(actions)):
            problem = f"shape {actions.shape}" if actions.shape != expected else "values that are not finite"
            raise ValueError(
                f"method {self.name!r}: act returned {problem}; it must return finite actions of shape {expected} "
                f"(one row of {self.robot.action_dim} per running episode)"
            )
        nowhere = np.full((count, 1), np.inf)
        self.last = PlanRecord(
            self._plans(observations, count),
            np.zeros((count, 1)),
            np.zeros(count, dtype=int),
            np.zeros((count, 1), dtype=bool),
            np.zeros(count, dtype=bool),
            nowhere,
            nowhere,
            {"act": seconds},
        )
        return actions

    def _plans(self, observations: list[Mapping[str, np.ndarray]], count: int) -> np.ndarray:
        """(E, 1, H, state_dim): the planner's planned positions in the states' position entries (the
        other entries unknown, NaN); without plans, H = 2 steps of NaN (no tracking error)."""
        given = getattr(self.planner, "plans", None)
        if given is None:
            return np.full((count, 1, 2, self.robot.state_dim), np.nan)
        positions = np.asarray(given, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[0] != count or positions.shape[1] < 2 or positions.shape[2] != 2:
            raise ValueError(
                f"method {self.name!r}: its plans have shape {positions.shape}; they must be (running episodes, H, 2) "
                f"= ({count}, H >= 2, 2), planned positions with plans[:, 0] the current one"
            )
        plans = np.full((count, 1, positions.shape[1], self.robot.state_dim), np.nan)
        plans[:, 0][..., list(self.robot.position_indices)] = positions
        return plans

    def reset(self, episodes: list[int] | None = None) -> None:
        """Nothing to forget here: an outside planner starts its episodes in its own `reset`."""


def as_method(thing: Any, name: str, source: str) -> Method:
    """A method of `thing`: a `Method` as it is, an `EpisodePlanner` (or a class of one, made with no
    arguments), or a callable Gymnasium policy; `source` says where it came from, in records and errors."""
    if isinstance(thing, Method):
        return thing
    if isinstance(thing, type) and _is_planner(thing):
        thing = thing()
    if _is_planner(thing):
        planner, kind = thing, "planner"
    elif callable(thing):
        planner, kind = GymnasiumPolicy(thing), "Gymnasium policy"
    else:
        raise TypeError(
            f"{source} is a {type(thing).__name__}, not a method: give a safediff.planning.Method, a planner with "
            "reset(robot, seeds) and act(observations, episodes) (safediff.planning.EpisodePlanner), or a "
            "callable Gymnasium policy(flat_observation) -> action"
        )
    if not NAME.fullmatch(name):
        raise ValueError(
            f"{source}: a method's name is lower-case letters, digits and underscores, starting with a letter (it "
            f"names results files), got {name!r}; give the object a `name` attribute that is one"
        )
    doc = (getattr(thing, "__doc__", None) or "").strip().splitlines()
    summary = doc[0] if doc and kind == "planner" else f"a {kind} from outside the package ({source})"
    return Method(
        name,
        summary,
        needs=(),
        planner=lambda models, config, seeds: OutsidePlanner(planner, models.robot, seeds, name),
        source=source,
    )


def _is_planner(thing: Any) -> bool:
    return callable(getattr(thing, "act", None)) and callable(getattr(thing, "reset", None))


def load_method(name: str) -> Method:
    """The method `name`: a registered one, or `module:ATTRIBUTE`, imported and registered (named after
    the object's `name` attribute, else the attribute's name in lower case)."""
    if ":" not in name:
        return get_method(name)
    known = [method for method in map(get_method, METHODS) if method.source == name]
    if known:  # an installed entry point's, or one loaded before
        return known[0]
    module_name, _, attribute = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"method {name!r}: cannot import module {module_name!r} ({error})") from None
    if not hasattr(module, attribute):
        public = sorted(a for a in vars(module) if not a.startswith("_"))
        raise ValueError(f"method {name!r}: module {module_name!r} has no attribute {attribute!r}; it has {public}")
    thing = getattr(module, attribute)
    own = getattr(thing, "name", None)
    method = as_method(thing, own if isinstance(own, str) else re.sub(r"\W", "_", attribute.lower()), name)
    existing = registered(method.name)
    if existing is not None:
        if existing is method:
            return existing
        raise ValueError(
            f"method {name!r} is named {method.name!r}, which {existing.source or 'the package'} registered "
            "already; give the object another `name`"
        )
    return register_method(method)


def entry_point_methods() -> list[Method]:
    """The methods of the installed packages' `safediff.methods` entry points; one that fails is skipped
    with a `MethodWarning` naming it, rather than breaking every list of methods."""
    found = []
    for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:  # its source is its object's module:ATTRIBUTE, so that --method naming that finds this method
            found.append(as_method(point.load(), point.name, point.value))
        except Exception as error:  # an installed package's failure must not break the package's own methods
            warnings.warn(
                f"entry point {point.name} = {point.value} ({ENTRY_POINT_GROUP}) skipped: {error}",
                MethodWarning,
                stacklevel=2,
            )
    return found
