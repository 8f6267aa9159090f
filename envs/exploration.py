"""How random data excite a robot: the action noise the offline data are collected with, and the
controls in which each actuator acts.

The paper collects its data with actions drawn uniformly and independently at every control
step. That covers a robot whose actuators act over their whole control range and that moves far
under white noise (the point mass, the quadrotor). A robot that integrates its actions slowly
(a car through the friction of its wheels) only jitters in place under white noise, and a motor
whose `forcerange` caps its force long before its `ctrlrange` ends spends most random controls
saturated. So a recipe (`Exploration`) says how actions follow each other in time, and where they
are drawn:

- `uniform`: independent and uniform at every step (the paper's);
- `held`: a uniform action held for `hold` steps, as OGBench's "explore" data do;
- `pink`: Gaussian noise whose spectrum falls as 1/f (Eberhard et al., ICLR 2023), `scale`
  standard deviations of each control's half-range, clipped to the range;
- `ou`: an Ornstein-Uhlenbeck process with a correlation time of `correlation` steps, the same
  scale and clipping.

For `pink` and `ou`, `common` is the share of each control's noise that all controls share (their
correlation): a robot that moves only when its actuators agree (a car's two wheels driving it
straight) turns on the spot under independent noise, and moves far under shared noise.

Every recipe draws in the unit cube, one entry per row of the robot's `ActionSet`, so that a
rotated action set (the quadrotor's total thrust and thrust difference) gets its noise in its own
coordinates. `controls="acting"` first shrinks a box action set to the controls where no actuator
saturates (`acting_range`, read from the compiled MuJoCo model).
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from typing import Literal

import mujoco
import numpy as np

from envs.robot import ActionSet

RECIPES = ("uniform", "held", "pink", "ou")
Recipe = Literal["uniform", "held", "pink", "ou"]
_OWN_PARAMETERS = {"uniform": (), "held": ("hold",), "pink": ("scale",), "ou": ("scale", "correlation")}
_MIXED = ("pink", "ou")  # the recipes with Gaussian noise, which `common` correlates across controls
SATURATION_WARNING_SHARE = 0.5  # `register` warns when more than this share of uniform actions saturate


class SaturationWarning(UserWarning):
    """A robot's action set reaches far beyond the controls where its actuators act."""


@dataclass(frozen=True)
class Exploration:
    """An action-noise recipe for offline data (see the module's docstring)."""

    recipe: Recipe = "held"
    hold: int = 10  # held: control steps each action is held
    scale: float = 0.5  # pink and ou: standard deviation, as a fraction of each control's half-range
    correlation: float = 10.0  # ou: correlation time, control steps
    common: float = 0.0  # pink and ou: the correlation between every two controls' noise, in [0, 1)
    # "acting": within the controls where every actuator acts (`acting_range`); "all": the whole action set
    controls: Literal["acting", "all"] = "acting"

    def __post_init__(self) -> None:
        if self.recipe not in RECIPES:
            raise ValueError(f"exploration recipe {self.recipe!r} is not one of {RECIPES}")
        if not (isinstance(self.hold, int) and self.hold >= 1):
            raise ValueError(f"exploration: hold must be a whole number of control steps >= 1, got {self.hold!r}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"exploration: scale must be positive, got {self.scale!r}")
        if not (np.isfinite(self.correlation) and self.correlation >= 1):
            raise ValueError(f"exploration: correlation must be at least 1 control step, got {self.correlation!r}")
        if not (np.isfinite(self.common) and 0.0 <= self.common < 1.0):
            raise ValueError(f"exploration: common must be in [0, 1), got {self.common!r}")
        if self.common and self.recipe not in _MIXED:
            raise ValueError(
                f"exploration: common correlates Gaussian noise, of {_MIXED}; recipe {self.recipe!r} has none"
            )
        if self.controls not in ("acting", "all"):
            raise ValueError(f"exploration: controls must be 'acting' or 'all', got {self.controls!r}")

    @classmethod
    def parse(cls, text: str) -> Exploration:
        """From the command line's spelling: a recipe, then its parameters, e.g. `held`, `pink,scale=0.3`,
        `uniform,controls=all`."""
        recipe, *options = [part.strip() for part in text.split(",")]
        kinds = {"hold": int, "scale": float, "correlation": float, "common": float, "controls": str}
        values: dict = {}
        for option in options:
            key, equals, value = option.partition("=")
            if not equals or key not in kinds:
                raise ValueError(
                    f"exploration option {option!r} is not NAME=VALUE with NAME one of {sorted(kinds)} "
                    f"(e.g. 'held,hold=5')"
                )
            kind = kinds[key]
            try:
                values[key] = kind(value)
            except ValueError:
                raise ValueError(f"exploration option {key}={value!r} is not a {kind.__name__}") from None
        return cls(recipe, **values)

    def describe(self) -> dict:
        """The recipe and the parameters it uses, as datasets record it (`common` where it is not 0, so
        that the records made before it existed still describe their data)."""
        used = _OWN_PARAMETERS[self.recipe] + (("common",) if self.common and self.recipe in _MIXED else ())
        own = {name: value for name, value in asdict(self).items() if name in used}
        return {"recipe": self.recipe, **own, "controls": self.controls}

    def __str__(self) -> str:
        described = self.describe()
        return ",".join([described.pop("recipe"), *(f"{k}={v}" for k, v in described.items())])

    def noise(self, actions: ActionSet, count: int, max_length: int, random: np.random.RandomState) -> ActionNoise:
        return ActionNoise(self, actions, count, max_length, random)


PAPERS = Exploration("uniform", controls="all")
# What a robot whose spec names no recipe is collected with: the recipe that covered robots best in
# docs/robots.md's measurements ("Will the planner learn my robot?").
DEFAULT = Exploration("held")


class ActionNoise:
    """Actions of `actions` for `count` trajectories at once: `restart(slots)` where trajectories
    begin (every slot before the first draw), `draw()` once per control step. Seeded by the
    collector's `random`, so a seed gives one file; `uniform` draws exactly as `ActionSet.sample`,
    the paper's data."""

    def __init__(
        self, recipe: Exploration, actions: ActionSet, count: int, max_length: int, random: np.random.RandomState
    ):
        self.recipe, self.actions, self.random, self.max_length = recipe, actions, random, max_length
        self.dim = dim = actions.dim
        self.step = np.zeros(count, dtype=np.int64)  # control steps since each trajectory began
        self.current = np.zeros((count, dim))
        self.sequences = np.zeros((count, max_length, dim)) if recipe.recipe == "pink" else None

    def restart(self, slots: np.ndarray) -> None:
        self.step[slots] = 0
        if self.recipe.recipe == "pink":
            noise = pink_noise(self.random, (len(slots), self.dim + self._shared), self.max_length)
            self.sequences[slots] = self._mixed(noise.transpose(0, 2, 1))
        elif self.recipe.recipe == "ou":  # from the process's stationary distribution
            self.current[slots] = self._mixed(self.random.normal(0.0, 1.0, size=(len(slots), self.dim + self._shared)))

    @property
    def _shared(self) -> int:
        """1 where the controls share a noise (`Exploration.common`), drawn as one more control's."""
        return int(self.recipe.common > 0)

    def _mixed(self, noise: np.ndarray) -> np.ndarray:
        """Unit-variance noise (..., dim + shared) as the controls' (..., dim): each control's own, plus the
        shared last entry where there is one, weighted so that every two controls correlate by `common`."""
        if not self._shared:
            return noise
        common = self.recipe.common
        return np.sqrt(1.0 - common) * noise[..., :-1] + np.sqrt(common) * noise[..., -1:]

    def draw(self) -> np.ndarray:
        recipe, random = self.recipe, self.random
        if recipe.recipe == "uniform":
            self.step += 1
            return self.actions.sample(random, len(self.step))
        if recipe.recipe == "held":
            fresh = self.step % recipe.hold == 0
            self.current[fresh] = random.uniform(-1.0, 1.0, size=(int(fresh.sum()), self.dim))
            unit = self.current
        elif recipe.recipe == "pink":
            unit = recipe.scale * self.sequences[np.arange(len(self.step)), np.minimum(self.step, self.max_length - 1)]
        else:
            keep = np.exp(-1.0 / recipe.correlation)
            fresh = self._mixed(random.normal(0.0, 1.0, size=(len(self.step), self.dim + self._shared)))
            self.current = keep * self.current + np.sqrt(1.0 - keep**2) * fresh
            unit = recipe.scale * self.current
        self.step += 1
        return self.actions.from_unit(np.clip(unit, -1.0, 1.0))


def pink_noise(random: np.random.RandomState, shape: tuple[int, ...], length: int) -> np.ndarray:
    """Gaussian sequences (shape + (length,)) of unit variance whose power falls as 1/f: white noise
    shaped in the frequency domain, the lowest frequency 1/length standing in for zero."""
    frequencies = np.fft.rfftfreq(length)
    frequencies[0] = 1.0 / length
    amplitude = frequencies**-0.5
    real = random.normal(size=shape + (len(frequencies),))
    imaginary = random.normal(size=shape + (len(frequencies),))
    imaginary[..., 0] = 0.0  # the mean and (for an even length) the Nyquist term are real
    if length % 2 == 0:
        imaginary[..., -1] = 0.0
    sequences = np.fft.irfft((real + 1j * imaginary) * amplitude, n=length)
    # Parseval: each real term (mean, Nyquist) adds amplitude^2 to the expected sum of x^2 times the
    # length, each complex one (counted with its conjugate) four times that
    weights = np.full_like(amplitude, 4.0)
    weights[0] = 1.0
    if length % 2 == 0:
        weights[-1] = 1.0
    return sequences / (np.sqrt(np.sum(weights * amplitude**2)) / length)


def acting_range(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """The controls of each actuator where its force still follows the control: within its
    ctrlrange and, for one whose force is its gain times the control (a motor), where that force
    stays inside its forcerange and, on a joint, gear times it inside the joint's actuatorfrcrange.
    A servo (position, velocity: a bias) acts over its whole ctrlrange."""
    count = model.nu
    low, high = np.full(count, -np.inf), np.full(count, np.inf)
    limited = model.actuator_ctrllimited.astype(bool)
    low[limited], high[limited] = model.actuator_ctrlrange[limited, 0], model.actuator_ctrlrange[limited, 1]
    gain = model.actuator_gainprm[:, 0]
    proportional = (
        (model.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED)
        & (model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE)
        & (gain != 0)
    )
    bounds = []
    forced = proportional & model.actuator_forcelimited.astype(bool)
    bounds.append((forced, model.actuator_forcerange / np.where(gain == 0, 1.0, gain)[:, None]))
    on_joint = proportional & (model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    joint = np.where(on_joint, model.actuator_trnid[:, 0], 0)
    gear = model.actuator_gear[:, 0]
    joint_limited = on_joint & model.jnt_actfrclimited[joint].astype(bool) & (gear != 0)
    scale = np.where(joint_limited, gain * gear, 1.0)
    bounds.append((joint_limited, model.jnt_actfrcrange[joint] / scale[:, None]))
    for rows, limits in bounds:
        ordered = np.sort(limits, axis=1)  # a negative gain or gear turns the range round
        low[rows] = np.maximum(low[rows], ordered[rows, 0])
        high[rows] = np.minimum(high[rows], ordered[rows, 1])
    return low, high


def restricted(actions: ActionSet, low: np.ndarray, high: np.ndarray) -> ActionSet:
    """The action set within the box [low, high]: itself where it lies inside, else the box's
    intersection with it (a box action set; a rotated one cannot be cut by a box and keep its form)."""
    bottom, top = actions.bounding_box
    if np.all(bottom >= low - 1e-12) and np.all(top <= high + 1e-12):
        return actions
    if not np.allclose(actions.matrix, np.diag(np.diag(actions.matrix))) or np.any(np.diag(actions.matrix) <= 0):
        raise ValueError(
            f"the action set reaches beyond the controls where the actuators act ({low.tolist()} to {high.tolist()}), "
            "and a rotated action set cannot be cut to a box; collect with Exploration(controls='all') or give the "
            "robot a box action set"
        )
    return ActionSet.box(np.maximum(bottom, low), np.minimum(top, high))


def saturated_share(actions: ActionSet, low: np.ndarray, high: np.ndarray, samples: int = 4096) -> float:
    """The share of the controls of uniform actions of the set that lie beyond [low, high] (a fixed sample)."""
    drawn = actions.sample(np.random.RandomState(0), samples)
    return float(np.mean((drawn < low) | (drawn > high)))


def warn_if_saturating(name: str, actions: ActionSet, model: mujoco.MjModel) -> None:
    """`register`'s warning, with the numbers, when most uniform actions saturate an actuator."""
    low, high = acting_range(model)
    share = saturated_share(actions, low, high)
    if share <= SATURATION_WARNING_SHARE:
        return
    bottom, top = actions.bounding_box
    cut = [
        f"{model.actuator(i).name or f'#{i}'} acts within [{low[i]:g}, {high[i]:g}] of [{bottom[i]:g}, {top[i]:g}]"
        for i in range(model.nu)
        if low[i] > bottom[i] + 1e-12 or high[i] < top[i] - 1e-12
    ]
    warnings.warn(
        f"robot {name!r}: {share:.0%} of uniform controls saturate its actuators ({'; '.join(cut)}: a force limit caps "
        "the force beyond); `safediff collect` draws within the range where they act (Exploration(controls="
        "'acting')), and the planner's actions beyond it do nothing more",
        SaturationWarning,
        stacklevel=4,  # the caller of `envs.register`
    )
