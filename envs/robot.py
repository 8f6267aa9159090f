"""What a robot is to the benchmark and to the planner: its MJCF scene plus one `RobotSpec`.

Adding a robot means writing its MJCF (a robot file and a scene that includes it, anywhere on
disk) and one spec like `envs.point_mass.SPEC`, then `envs.register(spec)`; the spec names its
scene by an absolute path, or by one relative to its `base` folder (`base=Path(__file__).parent`
for a scene beside the spec's module, as the example unicycle does). Everything else
(tasks, Gymnasium ids, rendering, data collection, the planner's defaults) is derived from
the spec. `envs.registry` checks the spec against its MJCF when it is registered.
"""

from __future__ import annotations

import functools
from dataclasses import InitVar, dataclass, field
from pathlib import Path
from typing import Callable, Literal

import mujoco
import numpy as np

Quantity = Literal["position", "velocity", "sin", "cos"]
_QUANTITIES = ("position", "velocity", "sin", "cos")


@dataclass(frozen=True)
class StateComponent:
    """One entry of the state vector: which joint it is read from, and how.

    `bound` is the half-width of the state set along this entry (paper Table I); it also
    normalises the entry to [-1, 1]. Sine and cosine entries have bound 1.
    """

    name: str
    joint: str
    quantity: Quantity
    bound: float

    def __post_init__(self) -> None:
        if self.quantity not in _QUANTITIES:
            raise ValueError(
                f"state component {self.name!r}: quantity must be one of {_QUANTITIES}, got {self.quantity!r}"
            )
        if not (np.isfinite(self.bound) and self.bound > 0):
            raise ValueError(f"state component {self.name!r}: bound must be positive and finite, got {self.bound}")


@dataclass(frozen=True, eq=False)
class ActionSet:
    """Feasible actions {a : low <= A a <= high}, where the rows of A are orthogonal.

    With orthogonal rows, A is a scaled rotation, so the Euclidean projection onto the set is
    a clip in the rotated coordinates: `project(a) = A^-1 clip(A a, low, high)`. A box is the
    case A = I; the quadrotor's thrust limits (total thrust and thrust difference) are the
    case A = [[1, 1], [1, -1]].
    """

    matrix: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        matrix = np.asarray(self.matrix, dtype=np.float64)
        low = np.asarray(self.low, dtype=np.float64)
        high = np.asarray(self.high, dtype=np.float64)
        if (
            matrix.ndim != 2
            or matrix.shape[0] != matrix.shape[1]
            or low.shape != (matrix.shape[0],)
            or high.shape != low.shape
        ):
            raise ValueError(
                f"action set: matrix must be square and low/high match its rows, got {matrix.shape}, {low.shape}, "
                f"{high.shape}"
            )
        gram = matrix @ matrix.T
        if not np.allclose(gram, np.diag(np.diag(gram))):
            raise ValueError("action set: the rows of matrix must be orthogonal, so that the projection is exact")
        if not np.all(low <= high):
            raise ValueError(f"action set: low must not exceed high, got low={low}, high={high}")
        object.__setattr__(self, "matrix", matrix)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "_inverse", np.linalg.inv(matrix))

    @classmethod
    def box(cls, low, high) -> ActionSet:
        low = np.asarray(low, dtype=np.float64)
        return cls(np.eye(low.size), low, high)

    @property
    def dim(self) -> int:
        return self.low.size

    def project(self, action, xp=np):
        """Nearest feasible action, for any leading batch shape: numpy arrays, or torch tensors
        with `xp=torch` (the planner's, in the tensor's dtype)."""
        dtype = np.float64 if xp is np else action.dtype
        matrix, inverse, low, high = (
            xp.asarray(v, dtype=dtype) for v in (self.matrix, self._inverse, self.low, self.high)
        )
        return xp.clip(xp.asarray(action, dtype=dtype) @ matrix.T, low, high) @ inverse.T

    def sample(self, random: np.random.RandomState, size: int | tuple[int, ...] = ()) -> np.ndarray:
        """Uniform over the set (a linear image of a uniform box is uniform)."""
        size = (size,) if isinstance(size, int) else tuple(size)
        return random.uniform(self.low, self.high, size=size + (self.dim,)) @ self._inverse.T

    def contains(self, action: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
        rotated = np.asarray(action, dtype=np.float64) @ self.matrix.T
        return np.all((rotated >= self.low - tolerance) & (rotated <= self.high + tolerance), axis=-1)

    @property
    def centre(self) -> np.ndarray:
        return self._inverse @ ((self.low + self.high) / 2)

    @property
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest box that holds the set: the action bounds used for normalisation."""
        corners = np.stack(np.meshgrid(*zip(self.low, self.high), indexing="ij"), axis=-1).reshape(-1, self.dim)
        vertices = corners @ self._inverse.T
        return vertices.min(axis=0), vertices.max(axis=0)


@dataclass(frozen=True, eq=False)
class RobotSpec:
    """Everything the benchmark and the planner need to know about one robot."""

    name: str  # registry name, e.g. "point_mass"
    title: str  # CamelCase name for Gymnasium ids, e.g. "PointMass"
    scene: str | Path  # MJCF scene: absolute, or relative to `base`; the spec holds it absolute
    state: tuple[StateComponent, ...]
    position: tuple[str, str]  # names of the state components that are the planar position
    plane: tuple[int, int]  # world axes (0 x, 1 y, 2 z) of the plane the robot moves in
    actions: ActionSet
    control_timestep: float
    episode_steps: int
    camera: str
    # Bounding radius in the plane of the robot's geoms; obstacles are inflated by it when
    # planning. None: measured from the MJCF at registration; given: checked against it there.
    radius: float | None = None
    horizon: int = 20  # planning horizon, control steps (the presets scale it); the paper's is 2 s
    arena: float = 5.0  # half-width of the square arena, m
    radius_geom: str | None = None  # sphere geom whose radius the `robot_radius` option sets
    # The equations of motion ds/dt = f(s, a) in the state's own coordinates, batched over
    # leading axes (the paper's; MuJoCo is checked against them in tests/test_physics.py). Only
    # the `oracle` planner reads them, as the true dynamics; None where a robot has none.
    equations: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    # The folder a relative `scene` is relative to, named by the spec's author rather than guessed
    # from the caller, so that a spec built by a function in another module still finds its scene.
    base: InitVar[str | Path | None] = None
    state_names: tuple[str, ...] = field(init=False)
    position_indices: tuple[int, int] = field(init=False)

    def __post_init__(self, base: str | Path | None) -> None:
        names = tuple(component.name for component in self.state)
        if len(set(names)) != len(names):
            raise ValueError(f"robot {self.name!r}: state component names must be unique, got {names}")
        missing = [p for p in self.position if p not in names]
        if missing:
            raise ValueError(f"robot {self.name!r}: position components {missing} are not in the state {names}")
        if len(set(self.plane)) != 2 or not set(self.plane) <= {0, 1, 2}:
            raise ValueError(
                f"robot {self.name!r}: plane must name two distinct world axes out of 0, 1, 2, got {self.plane}"
            )
        if self.horizon < 2:
            raise ValueError(
                f"robot {self.name!r}: the planning horizon must be at least 2 control steps, got {self.horizon}"
            )
        object.__setattr__(self, "scene", _resolve_scene(self.name, self.scene, base))
        object.__setattr__(self, "state_names", names)
        object.__setattr__(self, "position_indices", tuple(names.index(p) for p in self.position))

    @property
    def state_dim(self) -> int:
        return len(self.state)

    @property
    def action_dim(self) -> int:
        return self.actions.dim

    @property
    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        bound = np.array([component.bound for component in self.state])
        return -bound, bound

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.actions.bounding_box

    @property
    def normal_axis(self) -> int:
        """The world axis perpendicular to the robot's plane."""
        return ({0, 1, 2} - set(self.plane)).pop()

    def rest_state(self, position: np.ndarray) -> np.ndarray:
        """At `position`, at rest, every angle zero (the quadrotor upright)."""
        state = np.array([1.0 if component.quantity == "cos" else 0.0 for component in self.state])
        state[list(self.position_indices)] = position
        return state

    def random_state(self, random: np.random.RandomState) -> np.ndarray:
        """Uniform over the state set; angles uniform on the circle (data-collection start)."""
        state = np.empty(self.state_dim)
        angles: dict[str, float] = {}
        for i, component in enumerate(self.state):
            if component.quantity in ("sin", "cos"):
                angle = angles.setdefault(component.joint, random.uniform(-np.pi, np.pi))
                state[i] = np.sin(angle) if component.quantity == "sin" else np.cos(angle)
            else:
                state[i] = random.uniform(-component.bound, component.bound)
        return state

    def in_arena(self, position: np.ndarray) -> np.ndarray:
        return np.all(np.abs(position) <= self.arena, axis=-1)

    def integrate(self, states: np.ndarray, actions: np.ndarray, substeps: int = 10) -> np.ndarray:
        """The states one control step later under `equations`, actions held (zero-order hold and
        projected onto the action set, as the environment does); classical RK4 over `substeps`."""
        if self.equations is None:
            raise ValueError(f"robot {self.name!r} has no equations of motion (RobotSpec.equations)")
        actions, h = self.actions.project(actions), self.control_timestep / substeps
        f = lambda s: self.equations(s, actions)  # noqa: E731
        for _ in range(substeps):
            k1 = f(states)
            k2 = f(states + h / 2 * k1)
            k3 = f(states + h / 2 * k2)
            states = states + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(states + h * k3))
        return self._on_the_circle(states)

    @functools.cached_property
    def _angle_pairs(self) -> list[list[int]]:
        """The state indices of each angle's (sin, cos) pair."""
        joints = [c.joint for c in self.state if c.quantity == "sin"]
        return [
            [i for i, c in enumerate(self.state) if c.joint == joint and c.quantity in ("sin", "cos")]
            for joint in joints
        ]

    def _on_the_circle(self, states: np.ndarray) -> np.ndarray:
        """Each angle's (sin, cos) pair scaled back to unit length (integration drifts off it)."""
        for pair in self._angle_pairs:
            states[..., pair] = states[..., pair] / np.linalg.norm(states[..., pair], axis=-1, keepdims=True)
        return states


def _resolve_scene(robot: str, scene: str | Path, base: str | Path | None) -> Path:
    """`scene` as an absolute path: a relative one is joined to `base`, and refused without one."""
    scene = Path(scene).expanduser()
    if scene.is_absolute():
        return scene
    if base is None:
        raise ValueError(
            f"robot {robot!r}: scene {str(scene)!r} is a relative path, but no base folder says what it is relative "
            "to; fix: pass base=Path(__file__).parent (the folder of the module that defines the spec), or give the "
            "scene as an absolute path"
        )
    return (Path(base).expanduser() / scene).resolve()


class StateMap:
    """Between MuJoCo's (qpos, qvel) and a robot's state vector, for any leading batch shape.

    Each state entry gathers one number from [qpos, qvel]; angle entries then go through sin
    or cos. Used by the environment for one state and by data collection for many at once.
    """

    def __init__(self, robot: RobotSpec, model: mujoco.MjModel):
        joints = [model.joint(component.joint) for component in robot.state]
        quantity = np.array([component.quantity for component in robot.state])
        self.nq = model.nq
        self._gather = np.array(
            [j.dofadr[0] + model.nq if q == "velocity" else j.qposadr[0] for j, q in zip(joints, quantity)]
        )
        self._rows = {q: np.flatnonzero(quantity == q) for q in _QUANTITIES}

    def state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        state = np.concatenate([qpos, qvel], axis=-1)[..., self._gather]
        state[..., self._rows["sin"]] = np.sin(state[..., self._rows["sin"]])
        state[..., self._rows["cos"]] = np.cos(state[..., self._rows["cos"]])
        return state

    def write(self, state: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Write `state` (..., n) into `qpos` and `qvel` (same leading shape), in place."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape[-1] != len(self._gather) or not np.all(np.isfinite(state)):
            raise ValueError(f"robot state must have {len(self._gather)} finite entries, got shape {state.shape}")
        rows = self._rows
        qpos[..., self._gather[rows["position"]]] = state[..., rows["position"]]
        qvel[..., self._gather[rows["velocity"]] - self.nq] = state[..., rows["velocity"]]
        qpos[..., self._gather[rows["sin"]]] = np.arctan2(state[..., rows["sin"]], state[..., rows["cos"]])
