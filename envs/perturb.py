"""Model mismatch: perturbations of the simulated robot that the planner's models do not see.

A `Perturbation` is a task option (`NavigationTask(perturb=...)`, so `envs.load(..., task_kwargs=
{"perturb": {"mass": 2.0}})` and `gymnasium.make(id, perturb={"mass": 2.0})`). Its factors change
the episode's MuJoCo model (`NavigationPhysics.perturb`), always from the nominal values the
physics keeps, so that applying one twice, or at every reset, never compounds:

- `mass`: the mass and the rotational inertia of every body of the robot (the subtree of
  `RobotSpec.body`), times the factor;
- `gain`: every actuator's force, times the factor: MuJoCo's force is affine in the actuator's
  gain and bias parameters (gainprm[:3], biasprm[:3]), so scaling both scales a motor's or a
  servo's force exactly. Force limits (`forcerange`) are left alone: a capped actuator stays capped
  at its file's force;
- `damping`: the damping of the robot's joints (`dof_damping`), times the factor. A robot without
  damping is unchanged by it: the paper's point mass and quadrotor have none (their files declare
  no damping, as the paper's equations of motion have none); the example unicycle has its rolling
  resistance there (2 N s/m on the slides, 0.05 N m s on the yaw hinge).

The other two are the task's, between the planner and the physics:

- `delay`: whole control steps; the action applied at step t is the one commanded at step t - delay
  (zeros before the first, projected onto the action set as every command is);
- `noise`: the standard deviation of Gaussian noise added to the observed `state` only (each
  entry in its own unit: m, m/s, rad/s, and the unitless sine and cosine of an angle); reward,
  termination and the physics see the true state. Drawn from a generator of its own, seeded
  from the task's random stream at each episode's start, only when the noise is nonzero.

The privileged oracle plans on the nominal model (`NavigationPhysics.nominal_model`, which
`envs.rollout.Rollouts` copies) from the physics' true state: it sees neither the factors nor the
noise, and does not know of the delay. The defaults are the nominal values, and a nominal
perturbation changes nothing, bit for bit.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields

FACTORS = ("mass", "gain", "damping")  # those that change the physics' model


@dataclass(frozen=True)
class Perturbation:
    """How the simulated robot differs from the nominal one (see the module's docstring)."""

    mass: float = 1.0
    gain: float = 1.0
    damping: float = 1.0
    delay: int = 0
    noise: float = 0.0

    def __post_init__(self) -> None:
        for name in FACTORS:
            value = _number(name, getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"perturbation {name} is a factor on the nominal value: positive and finite, got {value}"
                )
            object.__setattr__(self, name, value)
        delay = _number("delay", self.delay)
        if not (math.isfinite(delay) and delay >= 0 and delay == int(delay)):
            raise ValueError(f"perturbation delay is a whole number of control steps >= 0, got {self.delay!r}")
        object.__setattr__(self, "delay", int(delay))
        noise = _number("noise", self.noise)
        if not (math.isfinite(noise) and noise >= 0):
            raise ValueError(
                f"perturbation noise is a standard deviation in the state's units: finite and >= 0, got {noise}"
            )
        object.__setattr__(self, "noise", noise)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, float]) -> Perturbation:
        """From {name: value}, e.g. {"mass": 2.0, "delay": 1}; unknown names are refused."""
        unknown = sorted(set(mapping) - set(cls.names()))
        if unknown:
            raise ValueError(f"unknown perturbation {', '.join(map(repr, unknown))}; known: {', '.join(cls.names())}")
        return cls(**mapping)

    @classmethod
    def parse(cls, items: Iterable[str]) -> Perturbation:
        """From the command line's NAME=VALUE items, e.g. ["mass=2.0", "delay=1"] (a string: one item)."""
        values: dict[str, float] = {}
        for item in [items] if isinstance(items, str) else items:
            name, equals, text = item.partition("=")
            name = name.strip()
            try:
                value = float(text)
            except ValueError:
                value = None
            if not equals or not name or value is None:
                raise ValueError(
                    f"perturbation {item!r} is not NAME=VALUE with a number, e.g. mass=2.0 or delay=1; names: "
                    f"{', '.join(cls.names())}"
                )
            if name in values:
                raise ValueError(f"perturbation {name!r} is given twice ({item!r}); give each name once")
            values[name] = value
        return cls.from_mapping(values)

    @classmethod
    def of(cls, value: Perturbation | Mapping[str, float] | None) -> Perturbation:
        """The task option as a perturbation: one already, a mapping of names, or None (nominal)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            return cls.from_mapping(value)
        raise TypeError(
            f"perturb must be a Perturbation, a mapping such as {{'mass': 2.0}}, or None, got {type(value).__name__}"
        )

    @property
    def nominal(self) -> bool:
        return self == Perturbation()

    def describe(self) -> dict[str, float]:
        """The entries that differ from the nominal ones (what a results record holds; {} when nominal)."""
        default = Perturbation()
        return {name: getattr(self, name) for name in self.names() if getattr(self, name) != getattr(default, name)}


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"perturbation {name} must be a number, got {value!r}")
    return float(value)
