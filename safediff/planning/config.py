"""The planner's settings. Which methods there are, and what each runs, is the registry's
(`safediff.planning.methods`)."""

from __future__ import annotations

from dataclasses import Field, dataclass, field, fields, is_dataclass, replace
from typing import TYPE_CHECKING

from safediff.planning.settings import (
    BarrierSettings,
    FeasibleSettings,
    MPCSettings,
    OracleSettings,
    SamplerSettings,
    as_floats,
    check_limits,
    check_numbers,
)

if TYPE_CHECKING:
    from envs import RobotSpec

SELECTIONS = ("value", "unmoved")
RANKINGS = ("value", "cost-to-go")  # `safediff.planning.ranking`
GOAL_OBSTACLES = ("dropped", "shrunk")  # `safediff.planning.cost_to_go.DistanceField.around`
AIMS = ("goal", "waypoint")  # what the models aim at (a waypoint: `cost_to_go.DistanceField.waypoint`)
GUIDANCE_TARGETS = ("value", "cost-to-go")  # what the guidance climbs (`safediff.planning.guidance`)
NO_DIFFUSION_LIMIT = 1000  # what bounds the denoising steps' settings without a diffusion model
UNMOVED_TOLERANCE = 0.02  # m: a plan the safety stages moved less than this is the model's own


@dataclass(frozen=True)
class PlannerConfig:
    """The settings every method shares, and each method's own in a dataclass of its module (in
    the order records list them)."""

    method: str = "projection"  # the registry's (`safediff.planning.methods`)
    batch: int = field(default=16, metadata={"help": "plans per episode, B"})
    scale: float = field(default=100.0, metadata={"help": "guidance scale, s"})
    # the reference takes 2; 1 costs half and plans as well (docs, "Speed")
    guide_steps: int = field(default=1, metadata={"help": "value-gradient steps per denoising step"})
    unguided_last: int = field(default=2, metadata={"help": "denoising steps at the end that run without guidance"})
    scale_by_variance: bool = field(
        default=True, metadata={"help": "multiply the value gradient by the denoising step's variance, Sigma_k"}
    )
    # the reference takes 10; fewer plan as well, faster (docs)
    warm_start: int = field(
        default=3,
        metadata={"help": "denoising steps after the first control step, K~; 0 plans from noise every step"},
    )
    warm_from_chosen: int = field(
        default=0,
        metadata={
            "help": "plans of a warm-started control step that start from the plan the robot executes, the others "
            "from their own last plans; 0: each from its own (the paper's). For a robot that must turn before it "
            "drives, plans that persist do not dither (docs/robots.md)"
        },
    )
    guidance: bool = field(default=True, metadata={"help": "guide the denoising by the value model's gradient"})
    margin: float = field(
        default=0.2,
        metadata={
            "help": "safety distance added to the robot's radius, in m of the paper's arena (scaled with the robot's)"
        },
    )
    iterations: int = field(default=10, metadata={"help": "projection passes where enlarged regions overlap"})
    consistent_velocities: bool = field(
        default=True, metadata={"help": "move the planned velocities with the projected positions"}
    )
    denoising: SamplerSettings = SamplerSettings()  # the sampler: the paper's DDPM, DDIM or a distilled model
    feasible: FeasibleSettings = FeasibleSettings()  # the `feasible` method's
    cbf: BarrierSettings = BarrierSettings()  # the `cbf` method's
    mpc: MPCSettings = MPCSettings()  # the `mppi` and `oracle` methods' MPPI update
    oracle: OracleSettings = OracleSettings()  # the `oracle` method's
    trace: bool = field(
        default=True,
        metadata={"help": "run the networks as traced TorchScript: the same numbers, less per-call overhead on CPU"},
    )
    selection: str = field(
        default="value",
        metadata={
            "help": "which plan runs: value, the safe plan of highest value (the paper's); unmoved, of the safe "
            f"plans those the last safety stages moved by at most {UNMOVED_TOLERANCE * 100:g} cm, else the least "
            "moved (ours: fewer collisions, docs/results.md)",
            "choices": SELECTIONS,
        },
    )

    ranking: str = field(
        default="value",
        metadata={
            "help": "what ranks the plans for the selection, value: the value model's prediction (the paper's); "
            "cost-to-go: minus the mean shortest-path length from the plan's positions to the goal around the "
            "observed static obstacles (docs/planner.md)",
            "choices": RANKINGS,
        },
    )

    goal_obstacles: str = field(
        default="dropped",
        metadata={
            "help": "the cost-to-go (the oracle's, and the cost-to-go ranking's) where a static obstacle's enlargement "
            "holds the goal: dropped, the way runs straight through it; shrunk, enlarged by less so that the goal "
            "lies just outside it, the way runs around it",
            "choices": GOAL_OBSTACLES,
        },
    )

    guide_by: str = field(
        default="value",
        metadata={
            "help": "what the guidance climbs, value: the value model's gradient (the paper's); cost-to-go: the "
            "value's own target with the shortest-path length to the goal around the observed static obstacles in "
            "place of the straight line, exact (docs/planner.md; a guided sampler only, ddpm or ddim)",
            "choices": GUIDANCE_TARGETS,
        },
    )

    aim: str | None = field(
        default=None,
        metadata={
            "help": "the goal the diffusion, value and distilled models are given, goal: the episode's (the paper's); "
            "waypoint: the farthest point of the shortest way to it around the observed static obstacles that the "
            "robot sees, the goal itself where it is in sight, so that plans go round a wall to its gap "
            "(docs/planner.md); default: the method's (waypoint for feasible, goal for the others)",
            "choices": AIMS,
        },
    )

    def __post_init__(self) -> None:
        as_floats(self, "scale", "margin")

    def margin_for(self, robot: RobotSpec) -> float:
        """The margin in `robot`'s arena: written for the paper's, scaled like its obstacles
        (`RobotSpec.length_scale`)."""
        return self.margin * robot.length_scale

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

    def check(self, diffusion_steps: int | None) -> None:
        """Refuse settings out of their range; the method is the registry's to check (`methods.get_method`).
        `diffusion_steps` None: no diffusion model (a method that reads none), whose steps bound nothing."""
        diffusion_steps = NO_DIFFUSION_LIMIT if diffusion_steps is None else diffusion_steps
        if self.selection not in SELECTIONS:
            raise ValueError(f"unknown selection {self.selection!r}; valid selections: {list(SELECTIONS)}")
        if self.ranking not in RANKINGS:
            raise ValueError(f"unknown ranking {self.ranking!r}; valid rankings: {list(RANKINGS)}")
        if self.guide_by not in GUIDANCE_TARGETS:
            raise ValueError(f"unknown guide_by {self.guide_by!r}; valid: {list(GUIDANCE_TARGETS)}")
        if self.aim not in (None, *AIMS):
            raise ValueError(f"unknown aim {self.aim!r}; valid: {list(AIMS)}")
        if self.goal_obstacles not in GOAL_OBSTACLES:
            raise ValueError(f"unknown goal_obstacles {self.goal_obstacles!r}; valid: {list(GOAL_OBSTACLES)}")
        check_limits(
            {
                "batch": (self.batch, 1, 4096),
                "guide_steps": (self.guide_steps, 0, 100),
                "warm_start": (self.warm_start, 0, diffusion_steps),
                "warm_from_chosen": (self.warm_from_chosen, 0, self.batch),
                "unguided_last": (self.unguided_last, 0, diffusion_steps),
                "iterations": (self.iterations, 1, 1000),
            }
        )
        check_numbers(
            {"scale": (self.scale, self.scale >= 0, ">= 0"), "margin": (self.margin, self.margin >= 0, ">= 0")}
        )
        self.denoising.check(diffusion_steps)
        self.feasible.check(diffusion_steps)
        self.cbf.check()
        self.mpc.check()
        self.oracle.check()


PLANNER_GROUP = "planner"  # the settings every method shares; each method's own are grouped by their field


def setting_groups() -> dict[str, tuple[type, list[Field]]]:
    """Every planner setting, by the flat name `PlannerConfig.with_settings` takes, in its group:
    PlannerConfig's own, then each method's settings dataclass by its field's name (the command line's
    option groups)."""
    defaults = PlannerConfig()
    groups: dict[str, tuple[type, list[Field]]] = {PLANNER_GROUP: (PlannerConfig, [])}
    for setting in fields(PlannerConfig):
        value = getattr(defaults, setting.name)
        if is_dataclass(value):
            groups[setting.name] = (type(value), list(fields(value)))
        else:
            groups[PLANNER_GROUP][1].append(setting)
    return groups
