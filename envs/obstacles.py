"""Obstacles over time (the constraint schedule), episode layouts and the scenarios that draw them.

`ObstacleSchedule` is the one source of truth for where every obstacle is at any time: the
environment moves the mocap bodies from it at every physics substep, and a planner asks it
for the unsafe regions over its horizon. Obstacles are circles or axis-aligned boxes in the
robot's plane, moving at constant velocity and bouncing off the arena walls: the velocity
component that would carry the obstacle through a wall flips sign, so the whole obstacle
stays inside the arena.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Literal, Mapping, Sequence

import numpy as np

from envs.files import write_atomically
from envs.robot import REFERENCE_SPEED, RobotSpec

Shape = Literal["circle", "box"]
SHAPES = ("circle", "box")


@dataclass(frozen=True)
class Obstacle:
    """A circle (`size` = (radius, radius)) or an axis-aligned box (`size` = half side lengths)."""

    shape: Shape
    center: tuple[float, float]
    size: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"obstacle shape must be one of {SHAPES}, got {self.shape!r}")
        for name in ("center", "size", "velocity"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (2,):
                raise ValueError(f"obstacle {name} must have two components, got {getattr(self, name)!r}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"obstacle {name} must be finite, got {value.tolist()}")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        size_name = "radius" if self.shape == "circle" else "half_size"
        if min(self.size) <= 0:
            raise ValueError(f"obstacle {size_name} must be positive, got {self.size}")
        if self.shape == "circle" and self.size[0] != self.size[1]:
            raise ValueError(f"circle radius must be one number, got size {self.size}")

    @classmethod
    def circle(cls, center, radius: float, velocity=(0.0, 0.0)) -> Obstacle:
        return cls("circle", center, (radius, radius), velocity)

    @classmethod
    def box(cls, center, half_size, velocity=(0.0, 0.0)) -> Obstacle:
        return cls("box", center, half_size, velocity)

    @property
    def moving(self) -> bool:
        return any(self.velocity)

    def to_dict(self) -> dict:
        entry: dict = {"shape": self.shape, "center": list(self.center)}
        if self.shape == "circle":
            entry["radius"] = self.size[0]
        else:
            entry["half_size"] = list(self.size)
        if self.moving:
            entry["velocity"] = list(self.velocity)
        return entry

    @classmethod
    def from_dict(cls, entry: dict) -> Obstacle:
        known = {"shape", "center", "radius", "half_size", "velocity"}
        unknown = set(entry) - known
        if unknown:
            raise ValueError(f"obstacle has unknown fields {sorted(unknown)}; known fields: {sorted(known)}")
        shape = entry.get("shape")
        if shape == "circle":
            if "radius" not in entry:
                raise ValueError("circle obstacle needs a 'radius'")
            return cls.circle(entry.get("center"), entry["radius"], entry.get("velocity", (0.0, 0.0)))
        if shape == "box":
            if "half_size" not in entry:
                raise ValueError("box obstacle needs a 'half_size'")
            return cls.box(entry.get("center"), entry["half_size"], entry.get("velocity", (0.0, 0.0)))
        raise ValueError(f"obstacle shape must be one of {SHAPES}, got {shape!r}")


def shape_distance(offset, half_sizes, is_box, xp=np):
    """Signed distance from `offset` (..., 2), a point relative to a shape's centre, to the surface
    of a circle (radius `half_sizes[..., 0]`) or an axis-aligned box (`half_sizes`); negative
    inside. Written with the functions numpy and torch share, so that the planner (`xp=torch`)
    and the benchmark measure with one formula."""
    excess = xp.abs(offset) - half_sizes
    box = xp.sqrt((xp.clip(excess, 0, None) ** 2).sum(-1)) + xp.clip(xp.amax(excess, -1), None, 0)
    circle = xp.sqrt((offset**2).sum(-1)) - half_sizes[..., 0]
    return xp.where(is_box, box, circle)


class ObstacleSchedule:
    """Obstacles and their motion, answering vectorised "where is every obstacle at these times"."""

    def __init__(self, obstacles: Sequence[Obstacle] = (), arena: float = 5.0):
        self.obstacles = tuple(obstacles)
        self.arena = float(arena)
        n = len(self.obstacles)
        self.centers = np.array([o.center for o in self.obstacles], dtype=np.float64).reshape(n, 2)
        self.sizes = np.array([o.size for o in self.obstacles], dtype=np.float64).reshape(n, 2)
        self.initial_velocities = np.array([o.velocity for o in self.obstacles], dtype=np.float64).reshape(n, 2)
        self.is_box = np.array([o.shape == "box" for o in self.obstacles], dtype=bool)
        outside = np.any(np.abs(self.centers) + self.sizes > self.arena, axis=1)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"obstacle {i}: center {self.obstacles[i].center} with size {self.obstacles[i].size} "
                f"reaches outside the arena of half-width {self.arena} m"
            )
        self._low = -self.arena + self.sizes  # the range of the centre along each axis
        self._width = 2 * (self.arena - self.sizes)
        self._still = self.initial_velocities == 0

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def moving(self) -> np.ndarray:
        return ~np.all(self._still, axis=1)

    def _unfolded(self, times: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=np.float64)[..., None, None]
        return np.mod(self.centers - self._low + self.initial_velocities * times, 2 * self._width)

    def positions(self, times) -> np.ndarray:
        """Centres at `times` (any shape), shape `times.shape + (n, 2)`."""
        return self.motion(times)[0]

    def velocities(self, times) -> np.ndarray:
        """Velocities at `times` (any shape), with the sign flips of the wall bounces so far."""
        return self.motion(times)[1]

    def motion(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Centres and velocities at `times` together (one evaluation of the bounces)."""
        phase = self._unfolded(times)
        folded = self._low + self._width - np.abs(phase - self._width)
        heading = np.where(phase < self._width, 1.0, -1.0)
        return np.where(self._still, self.centers, folded), self.initial_velocities * heading

    def over_horizon(self, start_time: float, dt: float, steps: int) -> np.ndarray:
        """Centres at `start_time + dt * t` for t = 0..steps-1, shape (steps, n, 2)."""
        return self.positions(start_time + dt * np.arange(steps))

    def signed_distance(self, points: np.ndarray, times) -> np.ndarray:
        """Distance from `points` (..., 2) to each obstacle's surface at `times` (broadcast with
        the points' leading shape), shape (..., n); negative inside."""
        offset = np.asarray(points, dtype=np.float64)[..., None, :] - self.positions(times)
        return shape_distance(offset, self.sizes, self.is_box)

    def to_list(self) -> list[dict]:
        return [o.to_dict() for o in self.obstacles]


@dataclass(frozen=True)
class Layout:
    """One episode's world: the obstacles, and optionally a fixed start and goal position.

    A layout decides the obstacles: the scenario it is used with draws none. The scenario still
    draws a missing start or goal at every episode, by its rules, and names the episodes in
    results, so a layout may hold only the kinds of obstacle its scenario has
    (`check_scenario`): no moving obstacle where the scenario has none moving ("static"), no
    obstacle at all where it has none ("empty").
    """

    obstacles: ObstacleSchedule
    start: tuple[float, float] | None = None
    goal: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("start", "goal"):
            value = getattr(self, name)
            if value is None:
                continue
            point = np.asarray(value, dtype=np.float64)
            if point.shape != (2,) or not np.all(np.isfinite(point)):
                raise ValueError(f"layout {name} must be two finite numbers, got {value!r}")
            if np.any(np.abs(point) > self.obstacles.arena):
                raise ValueError(
                    f"layout {name} {point.tolist()} lies outside the arena of half-width {self.obstacles.arena} m"
                )
            object.__setattr__(self, name, tuple(float(v) for v in point))

    def to_dict(self) -> dict:
        entry: dict = {"obstacles": self.obstacles.to_list()}
        if self.start is not None:
            entry["start"] = list(self.start)
        if self.goal is not None:
            entry["goal"] = list(self.goal)
        return entry

    def check_clearance(self, robot_radius: float) -> None:
        """Refuse a start where a robot of `robot_radius` touches an obstacle (it would collide
        at the first step), and a goal inside a static obstacle (it could never be reached)."""
        schedule = self.obstacles
        if self.start is not None and len(schedule):
            distance = schedule.signed_distance(np.asarray(self.start), 0.0)
            if distance.min() <= robot_radius:
                i = int(np.argmin(distance))
                where = "inside" if distance[i] <= 0 else f"{distance[i]:.3f} m from"
                raise ValueError(
                    f"layout start {list(self.start)} lies {where} obstacle {i} ({schedule.obstacles[i].to_dict()}): "
                    f"the robot (radius {robot_radius} m) "
                    f"would collide at once; keep the start more than {robot_radius} m from every obstacle"
                )
        static = np.flatnonzero(~schedule.moving)
        if self.goal is not None and len(static):
            distance = schedule.signed_distance(np.asarray(self.goal), 0.0)[static]
            if distance.min() <= 0:
                i = int(static[np.argmin(distance)])
                raise ValueError(
                    f"layout goal {list(self.goal)} lies inside static obstacle {i} "
                    f"({schedule.obstacles[i].to_dict()}), where it can never be reached"
                )

    def check_scenario(self, scenario: Scenario) -> None:
        """Refuse obstacles of a kind the scenario's own rules never draw (its obstacle counts), so
        that results named after a scenario hold only the obstacles it stands for."""
        schedule = self.obstacles
        moving = np.flatnonzero(schedule.moving)
        if len(moving) and not scenario.moving_count:
            i = int(moving[0])
            others = [name for name, rules in SCENARIOS.items() if rules.moving_count]
            raise ValueError(
                f"layout obstacle {i} ({schedule.obstacles[i].to_dict()}) moves, but scenario {scenario.name!r} "
                f"has no moving obstacles; use the layout with a scenario that has them ({_choices(others)}), "
                "or drop the obstacle's 'velocity'"
            )
        if len(schedule) and not sum(scenario.counts.values()):
            others = [name for name, rules in SCENARIOS.items() if sum(rules.counts.values())]
            raise ValueError(
                f"layout obstacle 0 ({schedule.obstacles[0].to_dict()}) is in a layout for scenario "
                f"{scenario.name!r}, which has no obstacles; use the layout with a scenario that has them "
                f"({_choices(others)}), or leave the layout's 'obstacles' empty"
            )

    @classmethod
    def from_dict(cls, entry: dict, arena: float = 5.0) -> Layout:
        if not isinstance(entry, dict):
            raise ValueError(
                "a layout is a JSON object with 'obstacles' (and optionally 'start' and 'goal'), got "
                f"{type(entry).__name__}"
            )
        unknown = set(entry) - {"obstacles", "start", "goal"}
        if unknown:
            raise ValueError(
                f"layout has unknown fields {sorted(unknown)}; known fields: ['goal', 'obstacles', 'start']"
            )
        items = entry.get("obstacles", [])
        if not isinstance(items, list):
            raise ValueError(f"layout 'obstacles' must be a list of obstacle objects, got {type(items).__name__}")
        obstacles = []
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise ValueError(
                    f"obstacle {i} must be an object with 'shape', 'center' and 'radius' or 'half_size', got {item!r}"
                )
            try:
                obstacles.append(Obstacle.from_dict(item))
            except (ValueError, TypeError) as error:
                raise ValueError(f"obstacle {i}: {error}") from error
        return cls(ObstacleSchedule(obstacles, arena), entry.get("start"), entry.get("goal"))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path, arena: float = 5.0) -> Layout:
        path = Path(path)
        try:
            entry = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"layout file {path} does not exist") from None
        except json.JSONDecodeError as error:
            raise ValueError(f"layout file {path} is not valid JSON: {error}") from None
        try:
            return cls.from_dict(entry, arena)
        except (ValueError, TypeError, AttributeError) as error:
            raise ValueError(f"layout file {path}: {error}") from error


def load_layouts(
    path: str | Path, arena: float, *, robot_radius: float | None = None, scenario: Scenario | None = None
) -> list[Layout]:
    """A layouts file: one layout per line as a JSON object (`Layout.to_dict`'s format), the layout of
    episode e on line e + 1, and no blank line (but the newline that ends the last). Each is checked
    as a single layout is: its fields and the `arena`, with `robot_radius` its start and goal
    (`Layout.check_clearance`), with `scenario` its kinds of obstacle (`Layout.check_scenario`). An
    error names the file and the line (counted from 1) and what is wrong there."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"layouts file {path} does not exist") from None
    except (IsADirectoryError, UnicodeDecodeError) as error:
        raise ValueError(f"layouts file {path} is not a text file of JSON lines ({error})") from None
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()  # the newline that ends the last line
    if not lines:
        raise ValueError(f"layouts file {path} holds no layout; write one JSON layout per line")
    layouts = []
    for number, line in enumerate(lines, 1):
        try:
            layouts.append(_checked_line(line, arena, robot_radius, scenario))
        except (ValueError, TypeError, AttributeError) as error:
            raise ValueError(f"layouts file {path}, line {number}: {error}") from None
    return layouts


def _checked_line(line: str, arena: float, robot_radius: float | None, scenario: Scenario | None) -> Layout:
    if not line.strip():
        raise ValueError("blank line; the file holds one layout on every line, with no blank lines")
    try:
        entry = json.loads(line)
    except json.JSONDecodeError as error:
        raise ValueError(
            f"not a JSON layout ({error}); each line holds one whole layout (a layout written over several lines is "
            "a single layout file, for --layout)"
        ) from None
    layout = Layout.from_dict(entry, arena)
    if robot_radius is not None:
        layout.check_clearance(robot_radius)
    if scenario is not None:
        layout.check_scenario(scenario)
    return layout


def save_layouts(path: str | Path, layouts: Sequence[Layout]) -> Path:
    """Write `layouts` as a layouts file (`load_layouts`), whole or not at all."""
    if not layouts:
        raise ValueError(f"no layouts to write to {path}: a layouts file holds at least one")
    text = "".join(json.dumps(layout.to_dict()) + "\n" for layout in layouts)
    return write_atomically(path, lambda partial: partial.write_text(text))


# m of the paper's arena: how far a robot's body may reach over the arena's edge at a start or goal drawn
# anywhere in it, as the paper's robots and the example unicycle may (radii 0.05, 0.1 and 0.117 m, so their
# layouts stay as they were); `Scenario.for_robot` keeps a larger robot to it
PAPER_EDGE_OVERLAP = 0.125
SCATTER_RESTARTS = 10  # scatters of a layout's obstacles before its rules are called impossible (1 in 1 500 needs 2)


class NoRoom(RuntimeError):
    """A scenario's rules found no place for an obstacle, a start or a goal within its `max_tries`."""


@dataclass(frozen=True)
class Scenario:
    """Rules for drawing a random layout (docs/protocol.md, "Scenarios").

    Box side lengths and circle radii are uniform in `size_range` (each box side drawn on its
    own); centres are at least `min_spacing` apart; each velocity component of a moving
    obstacle is uniform in +-`max_speed`. The start keeps `start_clearance` from every
    obstacle's surface; the goal lies farther than the goal radius from the start and keeps
    `goal_clearance` from every static obstacle.

    `SCENARIOS` hold the paper's rules, in the units of its robots (a +-`REFERENCE_ARENA` m arena,
    a top speed of `REFERENCE_SPEED` m/s); a task draws by `for_robot(robot)`, the rules scaled
    to its robot's arena and speed, so that a small or slow robot gets the paper's problem, not
    an impossible or a trivial one.
    """

    name: str
    static_boxes: int = 0
    static_circles: int = 0
    moving_boxes: int = 0
    moving_circles: int = 0
    size_range: tuple[float, float] = (0.1, 0.5)
    min_spacing: float = 2.0
    max_speed: float = 2.5
    start_clearance: float = 1.0
    goal_clearance: float = 0.2
    edge_clearance: float = 0.0  # the start and the goal keep this from the arena's edge (the paper's: none)
    max_tries: int = 10_000

    def for_robot(self, robot: RobotSpec) -> Scenario:
        """These rules scaled to `robot`: lengths (sizes, spacing, clearances) by its arena's
        half-width over `REFERENCE_ARENA`, obstacle speeds by its top speed over `REFERENCE_SPEED`.
        The goal keeps at least the robot's radius from every static obstacle, as the paper's
        clearance does for its robots: the robot fits where the goal is, not only at its edge
        (the Car, large for its arena, would otherwise get goals it can barely reach). The start and
        the goal keep the robot's radius from the arena's edge, less what the paper's robots may
        overlap it by (`PAPER_EDGE_OVERLAP`, scaled): a robot large for its arena does not start
        with its body over the edge (the Car could start 4 mm from it, and a car cannot step sideways).
        The paper's robots (factors exactly 1, radii below the clearances) get the rules unchanged, bit for bit."""
        length, speed = robot.length_scale, robot.top_speed / REFERENCE_SPEED
        low, high = self.size_range
        return replace(
            self,
            size_range=(low * length, high * length),
            min_spacing=self.min_spacing * length,
            max_speed=self.max_speed * speed,
            start_clearance=self.start_clearance * length,
            goal_clearance=max(self.goal_clearance * length, robot.radius),
            edge_clearance=max(self.edge_clearance * length, robot.radius - PAPER_EDGE_OVERLAP * length, 0.0),
        )

    def check_robot(self, robot: RobotSpec) -> None:
        """Refuse a robot too large for these rules' obstacles: two of them drawn as close as the
        rules allow (centres `min_spacing` apart, each reaching up to the largest size from its
        centre) must leave a gap the robot fits through. With the scaled rules (`for_robot`) the
        gap grows with the arena, so the fix is a larger arena; the start then keeps at least the
        robot's diameter from every obstacle too (the paper's start clearance equals its gap)."""
        if sum(self.counts.values()) < 2:
            return
        gap, width = self.min_spacing - 2 * self.size_range[1], 2 * robot.radius
        if gap >= width:
            return
        fix = (
            f"an arena of half-width at least {robot.arena * width / gap:.3g} m (RobotSpec.arena), a smaller robot, "
            "or the 'empty' scenario"
            if gap > 0
            else "draw the centres more than twice the largest size apart (Scenario.min_spacing)"
        )
        raise ValueError(
            f"scenario {self.name!r} cannot be given to robot {robot.name!r} (rule: two obstacles at the closest the "
            f"scenario draws them leave a gap the robot fits through): in its arena of half-width {robot.arena:g} m, "
            f"obstacle centres {self.min_spacing:g} m apart with sizes up to {self.size_range[1]:g} m leave a gap of "
            f"{gap:.3g} m, narrower than the robot ({width:.3g} m across); fix: {fix}"
        )

    def describe(self) -> dict:
        """The rules as numbers (m, m/s), for a record of what an evaluation's episodes were drawn by: as
        JSON holds them (a range is a list), so that a summary read back from its file equals the one written."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in asdict(self).items()
            if name != "max_tries" and not (name == "edge_clearance" and value == 0)  # records from before it match
        }

    def summary(self) -> str:
        """The rules in a few words, for a table's caption."""
        static = self.static_boxes + self.static_circles
        return f"{static} static and {self.moving_count} moving obstacles up to {self.max_speed:g} m/s"

    @property
    def moving_count(self) -> int:
        return self.moving_boxes + self.moving_circles

    @property
    def counts(self) -> dict[str, int]:
        return {"box": self.static_boxes + self.moving_boxes, "circle": self.static_circles + self.moving_circles}

    def sample_obstacles(self, random: np.random.RandomState, arena: float) -> ObstacleSchedule:
        return ObstacleSchedule(self._scatter(random, arena), arena)

    def _scatter(
        self, random: np.random.RandomState, arena: float, clear: Callable[[np.ndarray], bool] = lambda center: True
    ) -> list[Obstacle]:
        """The counted obstacles, each centre `min_spacing` from the others' and `clear` (a subclass's
        own rule: the gaps scenario keeps them off its wall). Where the obstacles placed first leave the
        next no room, it starts over from where the random state stands, so a layout drawn in one go is
        the layout it always was."""
        for _ in range(SCATTER_RESTARTS):
            try:
                return self._place(random, arena, clear)
            except NoRoom:
                continue
        raise NoRoom(
            f"scenario {self.name!r}: no valid obstacle centres in {SCATTER_RESTARTS} scatters of {self.max_tries} "
            "tries each; relax its rules"
        )

    def _place(
        self, random: np.random.RandomState, arena: float, clear: Callable[[np.ndarray], bool]
    ) -> list[Obstacle]:
        kinds = (
            [("box", False)] * self.static_boxes
            + [("circle", False)] * self.static_circles
            + [("box", True)] * self.moving_boxes
            + [("circle", True)] * self.moving_circles
        )
        low, high = self.size_range
        obstacles: list[Obstacle] = []
        for shape, moving in kinds:
            side = random.uniform(low, high, size=2)
            size = side / 2 if shape == "box" else np.full(2, side[0])
            center = self._draw(
                random,
                lambda: random.uniform(-arena + size, arena - size),
                lambda c: (
                    clear(c) and all(np.linalg.norm(c - np.array(o.center)) >= self.min_spacing for o in obstacles)
                ),
                "obstacle centres",
            )
            velocity = random.uniform(-self.max_speed, self.max_speed, size=2) if moving else np.zeros(2)
            obstacles.append(Obstacle(shape, center, size, velocity))
        return obstacles

    def sample_start(self, random: np.random.RandomState, obstacles: ObstacleSchedule) -> np.ndarray:
        reach = obstacles.arena - self.edge_clearance
        return self._draw(
            random,
            lambda: random.uniform(-reach, reach, size=2),
            lambda p: self._start_allowed(p, obstacles),
            "start positions",
        )

    def sample_goal(
        self, random: np.random.RandomState, obstacles: ObstacleSchedule, start, goal_radius: float
    ) -> np.ndarray:
        reach = obstacles.arena - self.edge_clearance
        return self._draw(
            random,
            lambda: random.uniform(-reach, reach, size=2),
            lambda g: self._goal_allowed(g, obstacles, start, goal_radius),
            "goal positions",
        )

    def _start_allowed(self, point: np.ndarray, obstacles: ObstacleSchedule) -> bool:
        return bool(np.all(obstacles.signed_distance(point, 0.0) >= self.start_clearance))

    def _goal_allowed(self, point: np.ndarray, obstacles: ObstacleSchedule, start, goal_radius: float) -> bool:
        static = ~obstacles.moving
        return np.linalg.norm(point - start) > goal_radius and bool(
            np.all(obstacles.signed_distance(point, 0.0)[static] >= self.goal_clearance)
        )

    def _draw(self, random, propose, accept, what: str) -> np.ndarray:
        for _ in range(self.max_tries):
            candidate = propose()
            if accept(candidate):
                return candidate
        raise NoRoom(f"scenario {self.name!r}: no valid {what} after {self.max_tries} tries; relax its rules")


@dataclass(frozen=True)
class GapScenario(Scenario):
    """Goals behind narrow gaps: a wall of boxes `2 * wall_half_thickness` thick along the arena's
    centre line (first plane coordinate 0), from border to border but for `gap_count` gaps (a
    number drawn uniformly in that range) of `gap_width` each, at random places along it; every
    piece of wall is at least as long as it is thick. The start lies on one side, the goal on the
    other, each more than `start_clearance` beyond the wall's faces, so that every path to the
    goal goes through a gap. The counted obstacles scatter by the usual rules, their centres
    `min_spacing - size_range[1]` from the wall, so that no obstacle narrows a gap: they leave at
    least as much room between themselves and the wall as between each other."""

    gap_width: float = 1.0
    gap_count: tuple[int, int] = (1, 2)
    wall_half_thickness: float = 0.25

    def __post_init__(self) -> None:
        low, high = self.gap_count
        if not (isinstance(low, int) and isinstance(high, int) and 1 <= low <= high):
            raise ValueError(
                f"scenario {self.name!r}: gap_count must be two whole numbers 1 <= low <= high, got {self.gap_count}"
            )
        if not (self.gap_width > 0 and self.wall_half_thickness > 0):
            raise ValueError(
                f"scenario {self.name!r}: gap_width and wall_half_thickness must be positive, got "
                f"{self.gap_width} and {self.wall_half_thickness}"
            )

    def summary(self) -> str:
        low, high = self.gap_count
        return f"{super().summary()}, the goal behind a wall with {low}-{high} gaps {self.gap_width:g} m wide"

    def for_robot(self, robot: RobotSpec) -> GapScenario:
        length = robot.length_scale
        return replace(
            super().for_robot(robot),
            gap_width=self.gap_width * length,
            wall_half_thickness=self.wall_half_thickness * length,
        )

    def check_robot(self, robot: RobotSpec) -> None:
        """The usual rule for the scattered obstacles, and a robot no wider than the gaps."""
        super().check_robot(robot)
        width = 2 * robot.radius
        if self.gap_width < width:
            raise ValueError(
                f"scenario {self.name!r} cannot be given to robot {robot.name!r} (rule: the robot fits through the "
                f"wall's gaps): in its arena of half-width {robot.arena:g} m the gaps are {self.gap_width:.3g} m wide, "
                f"narrower than the robot ({width:.3g} m across); fix: an arena of half-width at least "
                f"{robot.arena * width / self.gap_width:.3g} m (RobotSpec.arena), or a smaller robot"
            )

    @property
    def counts(self) -> dict[str, int]:
        counts = super().counts
        return {**counts, "box": counts["box"] + self.gap_count[1] + 1}  # the most pieces of wall

    def sample_obstacles(self, random: np.random.RandomState, arena: float) -> ObstacleSchedule:
        wall = ObstacleSchedule(self._wall(random, arena), arena)
        keep = self.min_spacing - self.size_range[1]
        scattered = self._scatter(random, arena, lambda c: bool(wall.signed_distance(c, 0.0).min() >= keep))
        return ObstacleSchedule(wall.obstacles + tuple(scattered), arena)

    def _wall(self, random: np.random.RandomState, arena: float) -> list[Obstacle]:
        count = random.randint(self.gap_count[0], self.gap_count[1] + 1)
        width, piece = self.gap_width, 2 * self.wall_half_thickness
        middle = arena - piece - width / 2  # the farthest a gap's middle may lie from the arena's centre
        middles = self._draw(
            random,
            lambda: np.sort(random.uniform(-middle, middle, size=count)),
            lambda m: bool(np.all(np.diff(m) >= width + piece)),
            "gap positions",
        )
        reach = arena * (1 - 1e-9)  # a nanometre inside the border: the pieces lie in the arena whatever the rounding
        ends = np.concatenate([[-reach], np.stack([middles - width / 2, middles + width / 2], axis=1).ravel(), [reach]])
        return [
            Obstacle.box((0.0, (low + high) / 2), (self.wall_half_thickness, (high - low) / 2))
            for low, high in zip(ends[::2], ends[1::2])
        ]

    def _beyond_wall(self, point: np.ndarray, side: float) -> bool:
        return bool(side * point[0] > self.wall_half_thickness + self.start_clearance)

    def _start_allowed(self, point: np.ndarray, obstacles: ObstacleSchedule) -> bool:
        return self._beyond_wall(point, np.sign(point[0])) and super()._start_allowed(point, obstacles)

    def _goal_allowed(self, point: np.ndarray, obstacles: ObstacleSchedule, start, goal_radius: float) -> bool:
        side = -1.0 if start[0] >= 0 else 1.0  # the other side of the wall from the start
        return self._beyond_wall(point, side) and super()._goal_allowed(point, obstacles, start, goal_radius)


def _choices(names: Sequence[str]) -> str:
    return " or ".join(f"--scenario {name}" for name in names) or "register one with envs.register_scenario"


_SCENARIOS: dict[str, Scenario] = {
    "empty": Scenario("empty"),
    "static": Scenario("static", static_boxes=5, static_circles=5),
    "dynamic": Scenario("dynamic", static_boxes=5, static_circles=5, moving_boxes=2, moving_circles=2),
    # Beyond the paper (docs/benchmark.md, "Harder scenarios"): twice the moving obstacles of "dynamic", twice as
    # fast (as fast as the robots), in the default pool's 8 + 8 slots; and goals behind a wall's narrow gaps.
    "crowded": Scenario(
        "crowded", static_boxes=4, static_circles=4, moving_boxes=4, moving_circles=4, max_speed=2 * 2.5
    ),
    "gaps": GapScenario("gaps", static_boxes=3, static_circles=3),
}
SCENARIOS: Mapping[str, Scenario] = MappingProxyType(_SCENARIOS)  # live, read-only: `envs.register_scenario` adds
