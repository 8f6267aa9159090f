"""Builds a robot's MuJoCo model: its MJCF scene plus a fixed pool of obstacle slots.

Slots are mocap bodies with one collision geom each, built in memory with `mujoco.MjSpec`
(no temporary files). Obstacles are extruded perpendicular to the robot's plane, so that
contacts with the robot happen exactly where the planar shapes overlap. Collision bits are set
here, whatever the MJCF says: every geom in the subtree of the body `robot` (a robot of several
bodies included) has contype 1 and conaffinity 0, armed obstacle geoms contype 0 and
conaffinity 1, scenery neither, so the only possible contacts are between the robot and an
obstacle.

The one exception is a robot geom in `VISUAL_GROUP`: it is drawn in frames and nothing else (no
contact, no mass, no part of the robot's radius), so a robot too small to see in the arena can
carry a larger picture of itself, its attitude included, without changing its physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from envs.robot import RobotSpec

STATIC_RGBA = (0.25, 0.65, 0.3, 1.0)
MOVING_RGBA = (0.1, 0.45, 0.35, 1.0)
PARKED_DEPTH = 100.0  # unused slots wait this far behind the plane, out of sight and out of reach
EXTRUSION = 0.1  # obstacles' half-thickness perpendicular to the plane, m
VISUAL_GROUP = 3  # geom group of a robot's drawn-only geoms (MuJoCo hides group 3 unless asked)


@dataclass(frozen=True)
class ObstaclePool:
    """How many obstacle slots of each shape a scene has (its most obstacles per episode)."""

    boxes: int = 8
    circles: int = 8

    def slot_names(self) -> tuple[list[str], list[str]]:
        return [f"box_{i}" for i in range(self.boxes)], [f"circle_{i}" for i in range(self.circles)]


def _rotation_to(axis: int) -> np.ndarray:
    """Quaternion turning the z axis onto world axis `axis` (the cylinders' axis)."""
    half = np.sqrt(0.5)
    return {2: np.array([1.0, 0, 0, 0]), 1: np.array([half, half, 0, 0]), 0: np.array([half, 0, half, 0])}[axis]


def parked_position(robot: RobotSpec) -> np.ndarray:
    position = np.zeros(3)
    position[robot.normal_axis] = PARKED_DEPTH if robot.normal_axis == 1 else -PARKED_DEPTH
    return position


def robot_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Which bodies belong to the subtree of the body `robot` (a boolean per body)."""
    in_subtree = np.zeros(model.nbody, dtype=bool)
    in_subtree[model.body("robot").id] = True
    for body in range(1, model.nbody):  # a parent's id is always smaller than its child's
        in_subtree[body] |= in_subtree[model.body_parentid[body]]
    return in_subtree


def robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Which geoms make up the robot's shape (a boolean per geom): those in the subtree of the
    body `robot`, less the drawn-only ones of `VISUAL_GROUP`."""
    return robot_bodies(model)[model.geom_bodyid] & (model.geom_group != VISUAL_GROUP)


def drawn_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Which geoms of the robot are drawn only (a boolean per geom): its `VISUAL_GROUP` geoms."""
    return robot_bodies(model)[model.geom_bodyid] & (model.geom_group == VISUAL_GROUP)


def load_scene(robot: RobotSpec) -> mujoco.MjSpec:
    if not Path(robot.scene).is_file():
        raise FileNotFoundError(
            f"robot {robot.name!r}: no MJCF scene at {robot.scene}; RobotSpec.scene is absolute or relative to the "
            "spec's base folder"
        )
    return mujoco.MjSpec.from_file(str(robot.scene))


def build_model(
    robot: RobotSpec, pool: ObstaclePool = ObstaclePool(), robot_radius: float | None = None
) -> mujoco.MjModel:
    spec = load_scene(robot)
    body = spec.body("robot")
    for geom in body.find_all(mujoco.mjtObj.mjOBJ_GEOM) if body is not None else ():
        if geom.group == VISUAL_GROUP:
            geom.mass = 0.0
    if robot_radius is not None:
        if robot.radius_geom is None:
            raise ValueError(
                f"robot {robot.name!r} has a fixed shape; robot_radius applies only to robots with a sphere geom"
            )
        if not (np.isfinite(robot_radius) and robot_radius > 0):
            raise ValueError(f"robot_radius must be positive and finite, got {robot_radius}")
        spec.geom(robot.radius_geom).size[0] = robot_radius
    box_names, circle_names = pool.slot_names()
    quat = _rotation_to(robot.normal_axis)
    for names, geom_type in ((box_names, mujoco.mjtGeom.mjGEOM_BOX), (circle_names, mujoco.mjtGeom.mjGEOM_CYLINDER)):
        for name in names:
            body = spec.worldbody.add_body(name=name, mocap=True, pos=parked_position(robot))
            size = np.full(3, 0.1)
            if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
                body.quat = quat
                size[1] = EXTRUSION
            else:
                size[robot.normal_axis] = EXTRUSION
            body.add_geom(name=name, type=geom_type, size=size, contype=0, conaffinity=0, rgba=STATIC_RGBA)
    model = spec.compile()
    is_robot = robot_geoms(model)
    model.geom_contype[:] = is_robot
    model.geom_conaffinity[:] = 0
    model.body_contype[:] = 0
    model.body_conaffinity[:] = 0
    model.body_contype[model.geom_bodyid[is_robot]] = 1
    return model


def bounding_radius(model: mujoco.MjModel, plane: tuple[int, int], directions: int = 720) -> float:
    """Radius of the smallest circle about the robot's position that holds its geoms' shadow on
    the plane, at the model's reference pose (every joint at 0).

    The farthest point of a convex shape from the origin is its support in some direction u,
    so the radius is the largest support value over in-plane unit directions u."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    is_robot = robot_geoms(model)
    angles = np.linspace(0, 2 * np.pi, directions, endpoint=False)
    u = np.zeros((directions, 3))
    u[:, plane[0]], u[:, plane[1]] = np.cos(angles), np.sin(angles)
    origin = data.xpos[model.body("robot").id]
    radius = 0.0
    for geom in np.flatnonzero(is_robot):
        local = u @ data.geom_xmat[geom].reshape(3, 3)  # u in the geom's frame
        radius = max(radius, float(np.max((data.geom_xpos[geom] - origin) @ u.T + _support(model, geom, local))))
    return radius


def _support(model: mujoco.MjModel, geom: int, u: np.ndarray) -> np.ndarray:
    """Support values of a geom centred at its frame's origin, for unit directions u (n, 3) in that frame."""
    size, kind = model.geom_size[geom], model.geom_type[geom]
    along = np.abs(u[:, 2])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.full(len(u), size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return size[1] * along + size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return size[1] * along + size[0] * np.sqrt(np.clip(1 - along**2, 0, None))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.abs(u) @ size
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return np.linalg.norm(u * size, axis=1)
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        return np.max(u @ model.mesh_vert[start : start + count].T, axis=1)
    raise ValueError(
        f"geom {model.geom(geom).name or geom!r} of the robot is of a type ({mujoco.mjtGeom(kind).name}) whose extent "
        "safediff cannot measure; use a sphere, capsule, cylinder, box, ellipsoid or mesh"
    )
