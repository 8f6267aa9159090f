"""What a robot is to the benchmark and to the planner: its MJCF file plus one `RobotSpec`.

Adding a robot means one spec like `envs.point_mass.SPEC` for its MJCF file (anywhere on disk,
written for safediff or another project's, used unmodified), then `envs.register(spec)`; the spec
names the file by an absolute path, or by one relative to its `base` folder
(`base=Path(__file__).parent` for a file beside the spec's module, as the example unicycle does),
and its root body (`body`). The arena around it is built by `envs.scene`. Everything else
(tasks, Gymnasium ids, rendering, data collection, the planner's defaults) is derived from
the spec. `envs.registry` checks the spec against its MJCF when it is registered.
"""

from __future__ import annotations

import functools
from dataclasses import InitVar, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Literal

import mujoco
import numpy as np

if TYPE_CHECKING:
    from envs.exploration import Exploration

REFERENCE_ARENA = 5.0  # m: the half-width of the paper's arena, the length the benchmark's settings are written for
REFERENCE_SPEED = 5.0  # m/s: the paper's robots' top speed (their velocity bound), the speed they are written for

Quantity = Literal["position", "velocity", "sin", "cos", "angular_velocity"]
_QUANTITIES = ("position", "velocity", "sin", "cos", "angular_velocity")


@dataclass(frozen=True)
class StateComponent:
    """One entry of the state vector: which joint it is read from, and how.

    A slide or hinge joint has its own axis: `position` and `velocity` read its coordinate and
    rate, `sin` and `cos` a hinge's angle. A free or ball joint is read along world axis `axis`
    (0 x, 1 y, 2 z), which it needs: on a free joint `position` and `velocity` are the body's
    translation and linear velocity along it; on a free or ball joint `sin` and `cos` are the
    heading about it (the angle the body has turned about that axis from the joint's reference
    orientation, qpos0) and `angular_velocity` the body's rotation rate about it.

    `bound` is the half-width of the state set along this entry (paper Table I); it also
    normalises the entry to [-1, 1]. Sine and cosine entries have bound 1.
    """

    name: str
    joint: str
    quantity: Quantity
    bound: float
    axis: int | None = None

    def __post_init__(self) -> None:
        if self.quantity not in _QUANTITIES:
            raise ValueError(
                f"state component {self.name!r}: quantity must be one of {_QUANTITIES}, got {self.quantity!r}"
            )
        if not (np.isfinite(self.bound) and self.bound > 0):
            raise ValueError(f"state component {self.name!r}: bound must be positive and finite, got {self.bound}")
        if self.axis not in (None, 0, 1, 2):
            raise ValueError(f"state component {self.name!r}: axis must be a world axis 0, 1 or 2, got {self.axis!r}")
        if self.quantity == "angular_velocity" and self.axis is None:
            raise ValueError(
                f"state component {self.name!r}: angular_velocity reads a free or ball joint about a world axis; give "
                "axis=0, 1 or 2 (a hinge's rate is its 'velocity')"
            )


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
        with `xp=torch` (the planner's, in the tensor's dtype and on its device)."""
        dtype, where = (np.float64, {}) if xp is np else (action.dtype, {"device": action.device})
        matrix, inverse, low, high = (
            xp.asarray(v, dtype=dtype, **where) for v in (self.matrix, self._inverse, self.low, self.high)
        )
        return xp.clip(xp.asarray(action, dtype=dtype) @ matrix.T, low, high) @ inverse.T

    def sample(self, random: np.random.RandomState, size: int | tuple[int, ...] = ()) -> np.ndarray:
        """Uniform over the set (a linear image of a uniform box is uniform)."""
        size = (size,) if isinstance(size, int) else tuple(size)
        return random.uniform(self.low, self.high, size=size + (self.dim,)) @ self._inverse.T

    def from_unit(self, unit: np.ndarray) -> np.ndarray:
        """The actions at `unit` in [-1, 1]^dim of the set's own (rotated) coordinates: -1 at `low`,
        1 at `high`; how action noise drawn in a cube becomes actions of the set."""
        middle, half = (self.low + self.high) / 2, (self.high - self.low) / 2
        return (middle + np.asarray(unit) * half) @ self._inverse.T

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
    # The robot's MJCF file, as its authors wrote it (another project's included): absolute, or
    # relative to `base`; the spec holds it absolute. The benchmark builds its arena around it (envs/scene.py).
    scene: str | Path
    state: tuple[StateComponent, ...]
    position: tuple[str, str]  # names of the state components that are the planar position
    plane: tuple[int, int]  # world axes (0 x, 1 y, 2 z) of the plane the robot moves in
    actions: ActionSet
    control_timestep: float
    episode_steps: int
    camera: str | None = None  # a camera of the robot's file for frames; None: the arena's view from the plane's normal
    # Bounding radius in the plane of the robot's geoms; obstacles are inflated by it when
    # planning. None: measured from the MJCF at registration; given: checked against it there.
    radius: float | None = None
    horizon: int = 20  # planning horizon, control steps (the presets scale it); the paper's is 2 s
    arena: float = 5.0  # half-width of the square arena, m
    # Top speed in the plane, m/s: the obstacles' speeds scale with it (`Scenario.for_robot`). None:
    # the smaller bound of the planar position's velocity entries (5 m/s for the paper's robots).
    speed: float | None = None
    radius_geom: str | None = None  # sphere geom whose radius the `robot_radius` option sets
    body: str = "robot"  # the robot's root body in its file: every geom below it that collides is the robot's shape
    # Whether the robot stands on the floor (touches it, drives through friction with it); None:
    # detected, true when its body has a free joint and gravity pulls along the plane's normal, toward -axis.
    ground: bool | None = None
    # The equations of motion ds/dt = f(s, a) in the state's own coordinates, batched over
    # leading axes (the paper's), for tests and diagnostics only: tests/test_physics.py checks MuJoCo
    # against them, and `safediff.models.errors.first_step_gaps` steps a plan's first action with
    # them (`integrate`). No planner reads them (the `oracle` plans through MuJoCo itself); None
    # where a robot has none.
    equations: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    # How its offline data are collected (`envs.exploration`): None, the recipe that covers robots
    # best (`envs.exploration.DEFAULT`); the paper's robots name the paper's uniform actions.
    exploration: Exploration | None = None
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
        if self.speed is not None and not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"robot {self.name!r}: speed must be positive and finite (m/s), got {self.speed}")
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
        """At `position`, at rest, every angle zero (the quadrotor upright; a free-joint robot, as
        `StateMap.write` sets it, upright at its rest height)."""
        state = np.array([1.0 if component.quantity == "cos" else 0.0 for component in self.state])
        state[list(self.position_indices)] = position
        return state

    def random_state(self, random: np.random.RandomState) -> np.ndarray:
        """Uniform over the state set; angles uniform on the circle (data-collection start)."""
        state = np.empty(self.state_dim)
        angles: dict[tuple[str, int | None], float] = {}
        for i, component in enumerate(self.state):
            if component.quantity in ("sin", "cos"):
                angle = angles.setdefault((component.joint, component.axis), random.uniform(-np.pi, np.pi))
                state[i] = np.sin(angle) if component.quantity == "sin" else np.cos(angle)
            else:
                state[i] = random.uniform(-component.bound, component.bound)
        return state

    @property
    def top_speed(self) -> float:
        """`speed`, or the smaller bound of the planar position's velocity entries."""
        if self.speed is not None:
            return self.speed
        return min(self.state[i].bound for i in self.velocity_indices)

    @property
    def length_scale(self) -> float:
        """The arena's half-width over the paper's (`REFERENCE_ARENA`): what the benchmark's lengths
        written for the paper's arena (obstacle sizes, the goal radius, the planner's margin) are
        multiplied by for this robot; exactly 1 for the paper's robots, which keep the paper's numbers."""
        return self.arena / REFERENCE_ARENA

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
    def velocity_indices(self) -> tuple[int, int]:
        """The state index of each planar position entry's velocity: the same joint's, along the same axis
        (registration checks that it exists)."""
        return tuple(
            next(
                i
                for i, c in enumerate(self.state)
                if c.quantity == "velocity" and (c.joint, c.axis) == (self.state[p].joint, self.state[p].axis)
            )
            for p in self.position_indices
        )

    @functools.cached_property
    def _angle_pairs(self) -> list[list[int]]:
        """The state indices of each angle's (sin, cos) pair."""
        angles = [(c.joint, c.axis) for c in self.state if c.quantity == "sin"]
        return [
            [i for i, c in enumerate(self.state) if (c.joint, c.axis) == angle and c.quantity in ("sin", "cos")]
            for angle in angles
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

    Each slide or hinge entry, and each free joint's translation or linear velocity along a world
    axis, gathers one number from [qpos, qvel]; hinge angles then go through sin or cos. A free or
    ball joint's heading and rotation rate about a world axis come from its quaternion and angular
    velocity. Writing a state sets each free or ball joint it reads whole: what the state leaves
    out is the joint's reference (qpos0: the rest height, upright) and at rest. Used by the
    environment for one state and by data collection for many at once.
    """

    def __init__(self, robot: RobotSpec, model: mujoco.MjModel):
        joints = [model.joint(component.joint) for component in robot.state]
        kinds = [int(joint.type[0]) for joint in joints]
        turning = np.array([kind in _TURNING and c.quantity in _TURNS for kind, c in zip(kinds, robot.state)])
        quantity = np.array([component.quantity for component in robot.state])
        axis = np.array([component.axis or 0 for component in robot.state])
        self.nq = model.nq
        self._gather = np.array(
            [j.dofadr[0] + model.nq if q == "velocity" else j.qposadr[0] for j, q in zip(joints, quantity)]
        ) + np.where(np.array(kinds) == _FREE, axis, 0)
        self._rows = {q: np.flatnonzero((quantity == q) & ~turning) for q in _QUANTITIES}
        self._cosines = np.array(  # the cos row of each hinge's sin row
            [next(i for i in self._rows["cos"] if joints[i].id == joints[row].id) for row in self._rows["sin"]],
            dtype=int,
        )
        self._free = [
            (model.jnt_qposadr[j], model.jnt_dofadr[j])
            for j in sorted({joint.id for joint, kind in zip(joints, kinds) if kind == _FREE})
        ]
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self._turning = [
            _Turning.of(model, data, j, robot.state)
            for j in sorted({joint.id for joint, kind in zip(joints, kinds) if kind in _TURNING})
        ]
        self._qpos0 = model.qpos0.copy()

    def state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        state = np.concatenate([qpos, qvel], axis=-1)[..., self._gather]
        state[..., self._rows["sin"]] = np.sin(state[..., self._rows["sin"]])
        state[..., self._rows["cos"]] = np.cos(state[..., self._rows["cos"]])
        for joint in self._turning:
            joint.read(qpos, qvel, state)
        return state

    def write(self, state: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Write `state` (..., n) into `qpos` and `qvel` (same leading shape), in place."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape[-1] != len(self._gather) or not np.all(np.isfinite(state)):
            raise ValueError(f"robot state must have {len(self._gather)} finite entries, got shape {state.shape}")
        for position, velocity in self._free:
            qpos[..., position : position + 3] = self._qpos0[position : position + 3]
            qvel[..., velocity : velocity + 3] = 0.0
        rows = self._rows
        qpos[..., self._gather[rows["position"]]] = state[..., rows["position"]]
        qvel[..., self._gather[rows["velocity"]] - self.nq] = state[..., rows["velocity"]]
        qpos[..., self._gather[rows["sin"]]] = np.arctan2(state[..., rows["sin"]], state[..., self._cosines])
        for joint in self._turning:
            joint.write(state, qpos, qvel)


_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_TURNING = (_FREE, _BALL)  # joints whose rotation is a quaternion
_TURNS = ("sin", "cos", "angular_velocity")  # what the state reads of such a joint's rotation


@dataclass(frozen=True, eq=False)
class _Turning:
    """A free or ball joint's rotation as the state reads it: the heading about one world axis
    (at most one, registration checks) and rotation rates about world axes.

    The body's world orientation is `frame * q` (q the joint's quaternion; `frame` is None for a
    free joint, whose q is the world orientation, and for a ball joint the parent's orientation
    times the body's, constant as nothing above it rotates, registration checks); `reference` is
    that orientation at qpos0. The heading about axis k is the angle of `orientation * reference^-1`,
    the turn from the reference, about k; its angular velocity (qvel) is in the body's frame.
    """

    quat: int  # qpos address of the quaternion
    spin: int  # qvel address of the angular velocity
    frame: np.ndarray | None
    reference: np.ndarray
    heading: tuple[int, int, int] | None  # (axis, sin row, cos row)
    rates: tuple[np.ndarray, np.ndarray]  # (rows, axes) of its angular_velocity entries

    @classmethod
    def of(cls, model: mujoco.MjModel, data: mujoco.MjData, joint: int, state: tuple[StateComponent, ...]) -> _Turning:
        name, free = model.joint(joint).name, int(model.jnt_type[joint]) == _FREE
        entries = [(i, c) for i, c in enumerate(state) if c.joint == name and c.quantity in _TURNS]
        rows = {c.quantity: i for i, c in entries if c.quantity != "angular_velocity"}
        heading = next((c.axis for _, c in entries if c.quantity == "sin"), None)
        quat, body = model.jnt_qposadr[joint] + (3 if free else 0), model.jnt_bodyid[joint]
        frame = None if free else _product(data.xquat[model.body_parentid[body]], model.body_quat[body])
        reference = model.qpos0[quat : quat + 4] if free else _product(frame, model.qpos0[quat : quat + 4])
        rates = [(i, c.axis) for i, c in entries if c.quantity == "angular_velocity"]
        return cls(
            quat=quat,
            spin=model.jnt_dofadr[joint] + (3 if free else 0),
            frame=frame,
            reference=reference,
            heading=None if heading is None else (heading, rows["sin"], rows["cos"]),
            rates=(np.array([r for r, _ in rates], dtype=int), np.array([a for _, a in rates], dtype=int)),
        )

    def read(self, qpos: np.ndarray, qvel: np.ndarray, state: np.ndarray) -> None:
        orientation = qpos[..., self.quat : self.quat + 4]
        if self.frame is not None:
            orientation = _product(self.frame, orientation)
        if self.heading is not None:
            axis, sin, cos = self.heading
            # Where the turn takes the axis i after k (j the one after i): atan2 of the turn's rotation
            # matrix entries (j, i) and (i, i), both times |turn|^2 (the same angle off unit length).
            w, *v = np.moveaxis(_product(orientation, _conjugate(self.reference)), -1, 0)
            vi, vj, vk = v[(axis + 1) % 3], v[(axis + 2) % 3], v[axis]
            angle = np.arctan2(2 * (vi * vj + w * vk), w * w + vi * vi - vj * vj - vk * vk)
            state[..., sin], state[..., cos] = np.sin(angle), np.cos(angle)
        rows, axes = self.rates
        if rows.size:
            world = np.einsum("...ij,...j->...i", _matrix(orientation), qvel[..., self.spin : self.spin + 3])
            state[..., rows] = world[..., axes]

    def write(self, state: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        orientation = np.broadcast_to(self.reference, state.shape[:-1] + (4,))
        if self.heading is not None:
            axis, sin, cos = self.heading
            orientation = _product(_about(axis, np.arctan2(state[..., sin], state[..., cos])), self.reference)
        qpos[..., self.quat : self.quat + 4] = (
            orientation if self.frame is None else _product(_conjugate(self.frame), orientation)
        )
        rows, axes = self.rates
        world = np.zeros(state.shape[:-1] + (3,))
        world[..., axes] = state[..., rows]
        qvel[..., self.spin : self.spin + 3] = np.einsum("...ji,...j->...i", _matrix(orientation), world)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products a b (w, x, y, z last), broadcast over leading axes."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    product = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    product[..., 0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    product[..., 1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    product[..., 2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    product[..., 3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return product


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _about(axis: int, angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by `angle` about world axis `axis`."""
    q = np.zeros(np.shape(angle) + (4,))
    q[..., 0], q[..., 1 + axis] = np.cos(angle / 2), np.sin(angle / 2)
    return q


def _matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4), normalised first (integration drifts off unit length)."""
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    matrix = np.empty(np.shape(q)[:-1] + (3, 3))
    matrix[..., 0, 0] = 1 - 2 * (y * y + z * z)
    matrix[..., 0, 1] = 2 * (x * y - w * z)
    matrix[..., 0, 2] = 2 * (x * z + w * y)
    matrix[..., 1, 0] = 2 * (x * y + w * z)
    matrix[..., 1, 1] = 1 - 2 * (x * x + z * z)
    matrix[..., 1, 2] = 2 * (y * z - w * x)
    matrix[..., 2, 0] = 2 * (x * z - w * y)
    matrix[..., 2, 1] = 2 * (y * z + w * x)
    matrix[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return matrix
