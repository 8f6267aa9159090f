"""What offline data hold, and whether a planner can learn a robot from them.

A diffusion planner can only plan the motions its data show. Random-action data that move the
robot a few centimetres per horizon teach it to stand still; controls beyond where the actuators
act (a motor's force limit) make the control behind a transition unknowable, so the inverse
dynamics cannot be learned. `coverage(dataset, robot)` measures both, from the data alone:

- displacement over one planning horizon, against what the robot covers at its top speed in that
  time (`RobotSpec.top_speed`);
- planar speeds and directions of travel;
- the share of control entries beyond the range where their actuator acts (`envs.exploration`);
- the share of the arena visited (cells of a 20 x 20 grid holding a state);
- for each control, the share of its variance that a quadratic fit of the transition
  (s_t, s_t+1 - s_t) explains on held-out transitions: near 1 where the transition determines the
  control, near 0 where it does not (a robot that does not move, saturated controls).

It warns where the data cannot teach a planner to move (`COVERAGE_WARNINGS`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

import envs
from envs.exploration import acting_range
from envs.files import write_atomically
from envs.scene import build_model
from safediff.data.dataset import Dataset, exploration_record

GRID = 20  # arena cells per side for the share visited
FIT_TRANSITIONS = 20_000  # transitions the quadratic fit is made from (and a fifth of it to test on)
WINDOWS = 20_000  # horizon windows the displacement is measured on
# The thresholds of the warnings: below a tenth of the reach per horizon, the plans of a planner
# trained on the data barely move (docs/robots.md: the Car's uniform data within its acting range
# moved 5 % of it); beyond half the controls saturated, or a control less than 0.9 explained by
# its transition, the inverse dynamics cannot be learned well.
COVERAGE_WARNINGS = {"displacement": 0.1, "saturated": 0.5, "explained": 0.9}


@dataclass(frozen=True)
class Coverage:
    """`coverage`'s measurements; `to_dict` is what `safediff collect` and `inspect` write as JSON."""

    robot: str
    trajectories: int
    transitions: int
    exploration: dict
    horizon_steps: int
    reach: float  # m: top speed times one horizon
    displacement_median: float  # m over one horizon
    displacement_p90: float
    speed_median: float  # m/s, planar
    speed_p90: float
    top_speed: float
    saturated: float  # share of control entries beyond the acting range
    acting_range: list  # [low, high] per control, read from the robot's compiled model
    arena_visited: float
    explained: list[float]  # per control: share of its variance a quadratic fit of the transition explains
    warnings: list[str] = field(default_factory=list)
    # for the figure: distributions
    displacements: np.ndarray = field(default=None, repr=False)
    speeds: np.ndarray = field(default=None, repr=False)
    directions: np.ndarray = field(default=None, repr=False)
    visits: np.ndarray = field(default=None, repr=False)

    def to_dict(self) -> dict:
        measured = {k: v for k, v in asdict(self).items() if not isinstance(v, np.ndarray)}
        return {**measured, "displacement_of_reach": self.displacement_median / self.reach}

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [
            f"coverage of {self.trajectories} trajectories of {self.robot} ({self.exploration['recipe']} actions):",
            f"  displacement over one horizon ({self.horizon_steps} steps): median {self.displacement_median:.3g} m, "
            f"90 % {self.displacement_p90:.3g} m, of {self.reach:.3g} m at top speed "
            f"({self.displacement_median / self.reach:.0%})",
            f"  planar speed: median {self.speed_median:.3g} m/s, 90 % {self.speed_p90:.3g} m/s, top speed "
            f"{self.top_speed:.3g} m/s",
            f"  controls beyond where the actuators act: {self.saturated:.0%}; arena visited: {self.arena_visited:.0%}",
            "  control explained by its transition: " + ", ".join(f"{value:.2f}" for value in self.explained),
        ]
        return "\n".join(lines + [f"  warning: {warning}" for warning in self.warnings])


def coverage(dataset: Dataset, robot: envs.RobotSpec, seed: int = 0) -> Coverage:
    """Measure what `dataset` of `robot` covers (see the module's docstring)."""
    dataset.check(robot)
    random = np.random.RandomState(seed)
    horizon = int(dataset.metadata.get("horizon", robot.horizon))
    position, velocity = list(robot.position_indices), list(robot.velocity_indices)
    states, actions = dataset.states.astype(np.float64), dataset.actions.astype(np.float64)

    first = dataset.windows(horizon, test=False)
    first = np.concatenate([first, dataset.windows(horizon, test=True)])
    first = random.choice(first, size=min(WINDOWS, len(first)), replace=False) if len(first) else first
    displacements = np.linalg.norm(states[first + horizon - 1][:, position] - states[first][:, position], axis=1)
    reach = robot.top_speed * (horizon - 1) * robot.control_timestep

    planar = states[:, velocity]
    speeds = np.linalg.norm(planar, axis=1)
    moving = speeds > 0.05 * robot.top_speed
    directions = np.arctan2(planar[moving, 1], planar[moving, 0])

    cells = np.clip(((states[:, position] + robot.arena) / (2 * robot.arena) * GRID).astype(int), 0, GRID - 1)
    visits = np.zeros((GRID, GRID))
    np.add.at(visits, (cells[:, 1], cells[:, 0]), 1)

    low, high = acting_range(build_model(robot, envs.ObstaclePool(0, 0)))
    # the data hold float32 actions: a control at the range's end is its float32 rounding
    bottom, top = low.astype(np.float32), high.astype(np.float32)
    saturated = float(np.mean((dataset.actions < bottom) | (dataset.actions > top)))
    explained = _explained(dataset, states, actions, random)
    found = Coverage(
        robot=robot.name,
        trajectories=dataset.trajectories,
        transitions=len(states),
        exploration=exploration_record(dataset.metadata),
        horizon_steps=horizon,
        reach=reach,
        displacement_median=float(np.median(displacements)) if len(displacements) else 0.0,
        displacement_p90=float(np.quantile(displacements, 0.9)) if len(displacements) else 0.0,
        speed_median=float(np.median(speeds)),
        speed_p90=float(np.quantile(speeds, 0.9)),
        top_speed=robot.top_speed,
        saturated=saturated,
        acting_range=[low.tolist(), high.tolist()],
        arena_visited=float(np.mean(visits > 0)),
        explained=explained,
        displacements=displacements,
        speeds=speeds,
        directions=directions,
        visits=visits,
    )
    return _with_warnings(found)


def _explained(dataset: Dataset, states: np.ndarray, actions: np.ndarray, random: np.random.RandomState) -> list:
    """Per control, 1 - held-out MSE / variance of a ridge fit on quadratic features of the
    transition, each feature scaled to unit spread."""
    ends = dataset.starts + dataset.lengths - 1
    rows = np.setdiff1d(np.arange(len(states)), ends)  # transitions within a trajectory
    rows = random.choice(rows, size=min(FIT_TRANSITIONS + FIT_TRANSITIONS // 5, len(rows)), replace=False)
    change = states[rows + 1] - states[rows]
    features = np.concatenate([states[rows], change], axis=1)
    features = (features - features.mean(axis=0)) / np.maximum(features.std(axis=0), 1e-12)
    upper = np.triu_indices(features.shape[1])
    quadratic = np.concatenate(
        [np.ones((len(rows), 1)), features, (features[:, :, None] * features[:, None, :])[:, upper[0], upper[1]]],
        axis=1,
    )
    train = len(rows) * 5 // 6
    targets = actions[rows]
    gram = quadratic[:train].T @ quadratic[:train]
    weights = np.linalg.solve(gram + 1e-3 * np.eye(len(gram)), quadratic[:train].T @ targets[:train])
    errors = quadratic[train:] @ weights - targets[train:]
    variance = targets[train:].var(axis=0)
    return [float(1 - e / v) if v > 0 else 0.0 for e, v in zip(np.mean(errors**2, axis=0), variance)]


def _with_warnings(found: Coverage) -> Coverage:
    limits, warnings = COVERAGE_WARNINGS, []
    share = found.displacement_median / found.reach
    if share < limits["displacement"]:
        warnings.append(
            f"the robot moves a median {found.displacement_median:.3g} m over one horizon, {share:.0%} of the "
            f"{found.reach:.3g} m it covers at top speed: a planner trained on these data learns to stand still; "
            "try actions held over several steps (`--exploration held`) or pink noise (`--exploration pink`)"
        )
    if found.saturated > limits["saturated"]:
        warnings.append(
            f"{found.saturated:.0%} of the controls lie beyond where the actuators act (a force limit caps them): the "
            "control behind a transition cannot be told; collect within the acting range (Exploration(controls="
            "'acting'), the default) and give the robot an action set within it"
        )
    poor = [i for i, value in enumerate(found.explained) if value < limits["explained"]]
    if poor:
        values = ", ".join(f"control {i}: {found.explained[i]:.2f}" for i in poor)
        warnings.append(
            f"the transition explains little of {values} (share of variance a quadratic fit explains): the inverse "
            "dynamics will be poor; states-actions plans (w/o ID) do not need it"
        )
    return replace(found, warnings=warnings)


def coverage_files(stem: Path) -> tuple[Path, Path]:
    """Where `write` puts the measurements and the figure: `<stem>.coverage.json` and `.png`."""
    return stem.with_name(stem.name + ".coverage.json"), stem.with_name(stem.name + ".coverage.png")


def write(found: Coverage, stem: Path) -> tuple[Path, Path]:
    """The measurements as JSON and the figure as PNG (`coverage_files`), atomically."""
    from safediff import figures

    data, picture = coverage_files(stem)
    write_atomically(data, lambda partial: partial.write_text(json.dumps(found.to_dict(), indent=2) + "\n"))
    pyplot = figures.pyplot()
    figure, axes = pyplot.subplots(1, 4, figsize=(16, 3.6))
    axes[0].hist(found.displacements, bins=40, color="tab:blue")
    axes[0].axvline(found.reach, color="black", linestyle="--", label="top speed x horizon")
    axes[0].set(xlabel=f"displacement over {found.horizon_steps} steps (m)", ylabel="windows")
    axes[0].legend()
    axes[1].hist(found.speeds, bins=40, color="tab:green")
    axes[1].axvline(found.top_speed, color="black", linestyle="--", label="top speed")
    axes[1].set(xlabel="planar speed (m/s)", ylabel="states")
    axes[1].legend()
    axes[2].hist(np.degrees(found.directions), bins=36, range=(-180, 180), color="tab:orange")
    axes[2].set(xlabel="direction of travel (degrees)", ylabel="moving states")
    image = axes[3].imshow(np.log1p(found.visits), origin="lower", cmap="viridis")
    axes[3].set(title=f"arena visited: {found.arena_visited:.0%}", xticks=[], yticks=[])
    figure.colorbar(image, ax=axes[3], label="log(1 + states)")
    figure.suptitle(f"{found.robot}: {found.trajectories} trajectories, {found.exploration['recipe']} actions")
    return data, figures.save(figure, picture)
