"""The planner's settings. Which methods there are, and what each runs, is the registry's
(`safediff.planning.methods`)."""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass, replace

from safediff.planning.barrier import BarrierSettings
from safediff.planning.feasibility import FeasibleSettings
from safediff.planning.mppi import MPCSettings
from safediff.planning.settings import as_floats, check_limits, check_numbers

SELECTIONS = ("value", "unmoved")
UNMOVED_TOLERANCE = 0.02  # m: a plan the safety stages moved less than this is the model's own (README)


@dataclass(frozen=True)
class PlannerConfig:
    """The settings every method shares, and each method's own in a dataclass of its module (in
    the order records list them)."""

    method: str = "projection"
    batch: int = 16  # B, plans per episode
    scale: float = 100.0  # s, guidance scale
    guide_steps: int = 1  # the reference: 2; 1 was measured as good and costs half (README, "Speed")
    unguided_last: int = 2  # no guidance in the last denoising steps
    scale_by_variance: bool = True
    # K~, denoising steps after the first control step (the reference: 10; measured, README);
    # 0 plans from noise every step
    warm_start: int = 3
    guidance: bool = True
    margin: float = 0.2  # m, safety distance added to the robot's radius
    iterations: int = 10  # projection passes where enlarged regions overlap
    consistent_velocities: bool = True  # move velocities with the projected positions
    feasible: FeasibleSettings = FeasibleSettings()  # the `feasible` method's
    cbf: BarrierSettings = BarrierSettings()  # the `cbf` method's
    mpc: MPCSettings = MPCSettings()  # the `mppi` and `oracle` methods'
    trace: bool = True  # run the networks as traced TorchScript: the same numbers, less per-call overhead on CPU
    # value: the safe plan of highest value (the paper); unmoved: of the safe plans, those the
    # last safety stages moved by at most UNMOVED_TOLERANCE, else the least moved (README, "Results")
    selection: str = "value"

    def __post_init__(self) -> None:
        as_floats(self, "scale", "margin")

    def with_settings(self, **settings) -> PlannerConfig:
        """This configuration with settings replaced by the names records and the command line give
        them, a method's own too (`samples=64` sets `mpc.samples`)."""
        groups = {f.name: getattr(self, f.name) for f in fields(self) if is_dataclass(getattr(self, f.name))}
        owner = {setting.name: group for group, value in groups.items() for setting in fields(value)}
        shared = {f.name for f in fields(self)} - set(groups)
        unknown = sorted(set(settings) - shared - set(owner))
        if unknown:
            raise ValueError(f"unknown planner settings {unknown}; the settings are {sorted(shared | set(owner))}")
        own: dict[str, dict] = {}
        for name in set(settings) & set(owner):
            own.setdefault(owner[name], {})[name] = settings.pop(name)
        return replace(self, **settings, **{group: replace(groups[group], **values) for group, values in own.items()})

    def check(self, diffusion_steps: int) -> None:
        """Refuse settings out of their range; the method is the registry's to check (`methods.get_method`)."""
        if self.selection not in SELECTIONS:
            raise ValueError(f"unknown selection {self.selection!r}; valid selections: {list(SELECTIONS)}")
        check_limits(
            {
                "batch": (self.batch, 1, 4096),
                "guide_steps": (self.guide_steps, 0, 100),
                "warm_start": (self.warm_start, 0, diffusion_steps),
                "unguided_last": (self.unguided_last, 0, diffusion_steps),
                "iterations": (self.iterations, 1, 1000),
            }
        )
        check_numbers(
            {"scale": (self.scale, self.scale >= 0, ">= 0"), "margin": (self.margin, self.margin >= 0, ">= 0")}
        )
        self.feasible.check(diffusion_steps)
        self.cbf.check()
        self.mpc.check()
