"""The planner's methods, each declared once: its name, its one-line help, the models it reads,
and how it is built. Everything that lists methods (the command line's choices and help, the
checks of a configuration, reproduce's tables, `make_planner`) reads this registry.

A method is one of two kinds:
- a choice of the safety stages that follow every denoising step of the diffusion planner
  (`Method.stages`, `safediff.planning.planner`):
  - `diffuser`: none, the Diffuser baseline;
  - `projection`: the paper's projection of the plan's positions out of the unsafe regions,
    with the velocities moved along and a state-action plan's actions projected onto the
    action set (`safediff.planning.projection`);
  - `cbf`: SafeDiffuser's robust-safe control-barrier-function diffuser, every denoising
    update kept inside the barrier condition of every region (`safediff.planning.barrier`);
  - `feasible`: the projection, then the plan made one the robot can follow (feasible actions
    rolled out through the learned forward model), checked at and between its steps
    (`safediff.planning.feasibility`);
- a planner of its own (`Method.planner`), which needs no diffusion model (`safediff.planning.mppi`):
  - `mppi`: sampling-based MPC (MPPI) on the forward model learned from the offline data: the
    model-based answer to the same offline problem;
  - `oracle`: the same MPC through each episode's own MuJoCo model with the true obstacle
    schedule, and a cost-to-go around the obstacles: a ceiling, privileged (it is given the
    episodes' environments, `BatchPlanner.bind`): a collision it avoids on a seed was avoidable.

A method of your own is added the same way, from any module (`register_method`); from then on
`safediff evaluate --method`, `reproduce`'s `safety_methods` and `make_planner` know it. A planner
or Gymnasium policy written outside the package becomes a method here too, and is driven through
the adapters of `safediff.planning.outside`:

- an entry point of the group `safediff.methods` in any installed package (its name is the
  method's name, its object the planner or policy), found the first time methods are listed;
- `--method module:ATTRIBUTE` (`load_method`), found from the working folder as every outside
  reference is (`envs.imports`), the method named after the object's `name` or the attribute.

This module imports no torch: a method's builder imports what it builds when it builds it, so the
command line lists the methods and their help at once.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from typing import TYPE_CHECKING, Any, Callable, Iterator

from envs.imports import import_object, is_reference, load_entry_points
from safediff.paths import train_command
from safediff.planning.config import PlannerConfig

if TYPE_CHECKING:
    from safediff.models.checkpoint import Models
    from safediff.planning.base import BatchPlanner
    from safediff.planning.step import SafetyStage, StageParts

# The models a method may read, by their kind as `safediff train` and the checkpoints name it (the `Models`
# field is the kind with "_" for "-"), each with what it is.
MODELS = {
    "diffusion": "the trajectory diffusion model",
    "value": "the value model",
    "inverse-dynamics": "the inverse dynamics model",
    "dynamics": "a forward dynamics model",
}
DIFFUSION_PLANNER = ("diffusion", "value", "inverse-dynamics")  # what the diffusion planner reads
NAME = re.compile(r"[a-z][a-z0-9_]*")  # a method's name is part of file names split at "-"
ENTRY_POINT_GROUP = "safediff.methods"


class MethodWarning(UserWarning):
    """An installed `safediff.methods` entry point that could not be made a method: it was skipped."""


@dataclass(frozen=True)
class Method:
    """A planning method. Give `stages` (the diffusion planner with these safety stages) or
    `planner` (a planner of its own), not both."""

    name: str
    summary: str  # one line, for the command line's help and the tables
    # the models it reads, kinds of `MODELS` ("inverse_dynamics", the field's spelling, is read as its kind);
    # the inverse dynamics only for plans of states
    needs: tuple[str, ...]
    stages: Callable[[StageParts], list[SafetyStage]] | None = None
    planner: Callable[[Models, PlannerConfig, list[int]], BatchPlanner] | None = None
    settings: str | None = None  # the field of `PlannerConfig` that holds its own settings, where it has any
    source: str | None = None  # where a method from outside the package came from (`safediff.planning.outside`)
    # the diffusion planner's sampler and aim where the configuration names none (`SamplerSettings`,
    # `PlannerConfig.aim`, `with_method_defaults`)
    sampler: str = "ddpm"
    aim: str = "goal"

    def __post_init__(self) -> None:
        object.__setattr__(self, "needs", tuple(name.replace("_", "-") for name in self.needs))
        if not NAME.fullmatch(self.name):
            raise ValueError(
                f"a method's name is lower-case letters, digits and underscores, starting with a letter (it names "
                f"results files), got {self.name!r}"
            )
        if (self.stages is None) == (self.planner is None):
            raise ValueError(
                f"method {self.name!r}: give stages (the diffusion planner's safety stages) or planner (a planner of "
                "its own), one of them"
            )
        own = [f.name for f in fields(PlannerConfig) if is_dataclass(getattr(PlannerConfig(), f.name))]
        if self.settings is not None and self.settings not in own:
            raise ValueError(
                f"method {self.name!r}: its settings are one of PlannerConfig's {own}, got {self.settings!r}"
            )
        unknown = [n for n in self.needs if n not in MODELS]
        if unknown:
            raise ValueError(f"method {self.name!r} needs unknown models {unknown}; the models are {list(MODELS)}")
        if self.stages is not None and not {"diffusion", "value"} <= set(self.needs):
            raise ValueError(
                f"method {self.name!r} runs the diffusion planner, which reads the diffusion and value models: list "
                f"them in its needs, e.g. needs={DIFFUSION_PLANNER}"
            )

    def check_models(self, models: Models) -> None:
        """Refuse models that lack one this method reads, naming the command that trains it."""
        for name in self.needs:
            if models.of_kind(name) is None and not (name == "inverse-dynamics" and models.trajectory != "states"):
                command = train_command(name, models.robot.name, trajectory=models.trajectory)
                loaded = " and load the models with dynamics=True" if name == "dynamics" else ""
                raise ValueError(f"method {self.name!r} needs {MODELS[name]}: train one with `{command}`{loaded}")


_REGISTRY: dict[str, Method] = {}
_ENTRY_POINTS_READ = False  # the installed packages' methods are read once, when methods are first listed


def _registry() -> dict[str, Method]:
    """Every registered method, the installed packages' entry points included (read on first use, so
    that importing the package imports no other package)."""
    global _ENTRY_POINTS_READ
    if not _ENTRY_POINTS_READ:
        _ENTRY_POINTS_READ = True
        # its source is its object's module:ATTRIBUTE, so that --method naming that finds this method
        entry_methods = load_entry_points(
            ENTRY_POINT_GROUP, lambda entry: as_method(entry.load(), entry.name, entry.value), MethodWarning
        )
        for method in entry_methods:
            if method.name not in _REGISTRY:
                _REGISTRY[method.name] = method
    return _REGISTRY


def register_method(method: Method) -> Method:
    """Add a method: from then on every list of methods holds it. A name is registered once."""
    if method.name in _registry():
        raise ValueError(f"a method named {method.name!r} is registered already; give yours another name")
    _REGISTRY[method.name] = method
    return method


def registered(name: str) -> Method | None:
    """The method registered under `name`, or None."""
    return _registry().get(name)


def get_method(name: str) -> Method:
    """The registered method of this name; an unknown one says which there are."""
    if name not in _registry():
        raise ValueError(
            f"unknown method {name!r}; valid methods: {list(_REGISTRY)} (a method of your own is added with "
            "safediff.planning.register_method, an entry point of the group safediff.methods, or "
            "--method module:ATTRIBUTE)"
        )
    return _REGISTRY[name]


def method_for(name: str, models: Models) -> Method:
    """The method, after checking that `models` hold every model it reads."""
    method = get_method(name)
    method.check_models(models)
    return method


def with_method_defaults(config: PlannerConfig, models: Models) -> PlannerConfig:
    """`config` with its method's sampler and aim where it names none: what a run records and a cell is
    keyed by. A method's `distilled` is the distilled model where `models` have one, else DDIM, the
    sampler it is distilled from."""
    method = registered(config.method)
    if config.aim is None:
        config = config.with_settings(aim=method.aim if method is not None else "goal")
    if config.denoising.sampler is not None:
        return config
    sampler = method.sampler if method is not None else "ddpm"
    if sampler == "distilled" and models.distilled is None:
        sampler = "ddim"
    return config.with_settings(sampler=sampler)


def diffusion_method(name: str, models: Models) -> Method:
    """The method, checked to be one of the diffusion planner's, with its models."""
    method = method_for(name, models)
    if method.stages is None:
        raise ValueError(
            f"method {name!r} is a planner of its own, not the diffusion planner with safety stages: build it with "
            "safediff.planning.make_planner(models, config, seeds)"
        )
    return method


class _Names(Sequence):
    """The names of the registered methods that `keep`, in the order they were registered, read
    when used: a method registered after this module was imported is in it."""

    def __init__(self, keep: Callable[[Method], bool]):
        self.keep = keep

    def _names(self) -> tuple[str, ...]:
        return tuple(name for name, method in _registry().items() if self.keep(method))

    def __getitem__(self, index):
        return self._names()[index]

    def __len__(self) -> int:
        return len(self._names())

    def __repr__(self) -> str:
        return repr(self._names())


class _Summaries(Mapping):
    """Every registered method's one-line help, by name."""

    def __getitem__(self, name: str) -> str:
        return get_method(name).summary

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_registry()))

    def __len__(self) -> int:
        return len(_registry())


METHODS = _Names(lambda method: True)
NEEDS_DYNAMICS = _Names(lambda method: "dynamics" in method.needs)  # plans rolled out through the forward model
WITHOUT_DIFFUSION = _Names(lambda method: "diffusion" not in method.needs)  # the MPC baselines, outside planners
METHOD_SUMMARIES = _Summaries()


def methods_help() -> str:
    """Every method with its one-line help and the models it reads, for the command line."""
    listed = "; ".join(f"{m.name}: {m.summary} ({models_help(m)})" for m in _registry().values())
    return f"{listed}. `safediff train MODEL --robot R --preset P` trains each model (into runs/P/R)"


def models_help(method: Method) -> str:
    """The models `method` reads, as `safediff train` names them."""
    if not method.needs:
        return "reads no model"
    return "reads " + ", ".join(method.needs)


def as_method(thing: Any, name: str, source: str) -> Method:
    """A method of `thing`: a `Method` as it is, an `EpisodePlanner` (or a class of one, made with no
    arguments), or a callable Gymnasium policy; `source` says where it came from, in records and errors."""
    if isinstance(thing, Method):
        return thing
    if isinstance(thing, type) and _is_planner(thing):
        thing = thing()
    if _is_planner(thing):
        kind = "planner"
    elif callable(thing):
        kind = "Gymnasium policy"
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
    return Method(name, summary, needs=(), planner=_OutsideBuilder(thing, name), source=source)


def _is_planner(thing: Any) -> bool:
    return callable(getattr(thing, "act", None)) and callable(getattr(thing, "reset", None))


@dataclass(frozen=True)
class _OutsideBuilder:
    """Builds the adapter (`safediff.planning.outside`) that drives an outside planner or policy."""

    thing: Any
    name: str

    def __call__(self, models: Models, config: PlannerConfig, seeds: list[int]) -> BatchPlanner:
        from safediff.planning.outside import GymnasiumPolicy, OutsidePlanner

        planner = self.thing if _is_planner(self.thing) else GymnasiumPolicy(self.thing)
        return OutsidePlanner(planner, models.robot, seeds, self.name)


def load_method(name: str) -> Method:
    """The method `name`: a registered one, or `module:ATTRIBUTE`, imported and registered (named after
    the object's `name` attribute, else the attribute's name in lower case)."""
    if not is_reference(name):
        return get_method(name)
    known = [method for method in map(get_method, METHODS) if method.source == name]
    if known:  # an installed entry point's, or one loaded before
        return known[0]
    thing = import_object(name, "method")
    own = getattr(thing, "name", None)
    attribute = name.partition(":")[2]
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


# The built-in methods' builders import their stages when they build them (see the module's docstring).
def _projection(parts: StageParts) -> list[SafetyStage]:
    return [parts.projection]


def _cbf(parts: StageParts) -> list[SafetyStage]:
    from safediff.planning.barrier import BarrierUpdate

    return [BarrierUpdate(parts.config.cbf, parts.projection)]


def _feasible(parts: StageParts) -> list[SafetyStage]:
    from safediff.planning.feasibility import MakeFeasible

    feasible = MakeFeasible(
        parts.robot, parts.config.feasible, parts.rollout, parts.inverse, parts.action_set, parts.projection
    )
    return [parts.projection, feasible]


def _mppi(models: Models, config: PlannerConfig, seeds: list[int]) -> BatchPlanner:
    from safediff.planning.mppi import LearnedMPC

    return LearnedMPC(models, config, seeds)


def _oracle(models: Models, config: PlannerConfig, seeds: list[int]) -> BatchPlanner:
    from safediff.planning.mppi import OracleMPC

    return OracleMPC(models.robot, config, seeds)


# In the order of the safety table's columns: the Diffuser baseline, the paper's projection, the
# other safety stages, then the planners of their own.
BUILT_IN = (
    Method(
        "diffuser",
        "the Diffuser baseline: the same planner with no safety stage",
        DIFFUSION_PLANNER,
        stages=lambda parts: [],
    ),
    Method(
        "projection",
        "the paper's: every denoised plan projected out of the obstacles",
        DIFFUSION_PLANNER,
        stages=_projection,
    ),
    Method(
        "cbf",
        "SafeDiffuser's barrier: every denoising update kept inside a barrier condition",
        DIFFUSION_PLANNER,
        stages=_cbf,
        settings="cbf",
    ),
    Method(
        "feasible",
        "ours: the projection, then a plan the robot can follow (learned forward model), checked between steps",
        (*DIFFUSION_PLANNER, "dynamics"),
        stages=_feasible,
        settings="feasible",
        sampler="distilled",
        aim="waypoint",
    ),
    Method(
        "mppi",
        "sampling MPC on the forward model learned from the data, no diffusion model",
        ("dynamics",),
        planner=_mppi,
        settings="mpc",
    ),
    Method(
        "oracle",
        "MPPI through each episode's own MuJoCo model, around the obstacles: a ceiling",
        (),
        planner=_oracle,
        settings="oracle",
    ),
)
_REGISTRY.update((method.name, method) for method in BUILT_IN)
