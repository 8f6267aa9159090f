"""Builds a robot's MuJoCo model: its MJCF scene plus a fixed pool of obstacle slots.

Slots are mocap bodies with one collision geom each, built in memory with `mujoco.MjSpec`
(no temporary files). Obstacles are extruded perpendicular to the robot's plane, so that
contacts with the robot happen exactly where the planar shapes overlap. Collision bits: the
robot's geoms have contype 1 and conaffinity 0, obstacle geoms contype 0 and conaffinity 1,
scenery neither, so the only possible contacts are between the robot and an obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

import mjcf
from envs.robot import RobotSpec

STATIC_RGBA = (0.25, 0.65, 0.3, 1.0)
MOVING_RGBA = (0.1, 0.45, 0.35, 1.0)
PARKED_DEPTH = 100.0  # unused slots wait this far behind the plane, out of sight and out of reach
EXTRUSION = 0.1  # obstacles' half-thickness perpendicular to the plane, m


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


def build_model(robot: RobotSpec, pool: ObstaclePool = ObstaclePool(), robot_radius: float | None = None) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(mjcf.path(robot.scene)))
    if robot_radius is not None:
        if robot.radius_geom is None:
            raise ValueError(f"robot {robot.name!r} has a fixed shape; robot_radius applies only to robots with a sphere geom")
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
    return spec.compile()
