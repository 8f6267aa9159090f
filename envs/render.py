"""Off-screen frames of an arena: the MuJoCo scene plus lines and points drawn in the robot's plane.

Overlays are how a planner shows its sampled plans and how a video shows the robot's trail;
they are given in plane coordinates (the robot's position coordinates) and drawn slightly in
front of the scene, as seen from the camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import mujoco
import numpy as np

from envs import _gl, scene
from envs._gl import RenderingUnavailable
from envs.navigation import NavigationPhysics

OVERLAY_OFFSET = 0.05  # m toward the camera from the obstacles' near face, so overlays sit on top of the scene
HALO = 0.2  # m, radius of the translucent disc that marks the (small) robot in frames


@dataclass(frozen=True)
class Polyline:
    """A path through `points` (n, 2), drawn as line segments `width` pixels wide (lines, not
    capsules: a batch of 16 plans as capsules took 0.85 s a frame on a CPU renderer, as lines 35 ms)."""

    points: np.ndarray
    rgba: tuple[float, float, float, float] = (0.2, 0.4, 0.9, 0.8)
    width: float = 2.0


@dataclass(frozen=True)
class Markers:
    """Spheres of radius `radius` at `points` (n, 2)."""

    points: np.ndarray
    rgba: tuple[float, float, float, float] = (0.9, 0.2, 0.2, 1.0)
    radius: float = 0.05


Overlay = Union[Polyline, Markers]


class Renderer:
    """Renders a `NavigationPhysics` from the robot's camera (top-down or side view)."""

    def __init__(
        self,
        physics: NavigationPhysics,
        width: int = 640,
        height: int = 480,
        camera: str | None = None,
        max_geom: int = 10_000,
    ):
        if width < 2 or height < 2 or width % 2 or height % 2:
            raise ValueError(
                f"frame size must be even and at least 2x2 pixels (video encoders need it), got {width}x{height}"
            )
        self.physics = physics
        model = physics.model.ptr
        self.camera = camera or physics.robot.camera or scene.CAMERA
        try:
            camera_id = model.camera(self.camera).id
        except KeyError:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"unknown camera {self.camera!r}; cameras of this scene: {names}") from None
        if _gl.BACKEND_PROBLEM:
            raise RenderingUnavailable(f"cannot render: {_gl.BACKEND_PROBLEM}")
        try:
            self._renderer = mujoco.Renderer(model, height, width, max_geom=max_geom)
        except ValueError:
            raise
        except Exception as error:  # the GL backend failed to start
            raise RenderingUnavailable(
                f"cannot render with MUJOCO_GL={_gl.BACKEND}: {error}; {_gl.INSTALL_HELP}"
            ) from error
        robot = physics.robot
        arena = scene.arena(robot, model)
        toward_camera = np.sign(model.cam_pos[camera_id, robot.normal_axis])
        self._lift = np.zeros(3)
        self._lift[robot.normal_axis] = (
            arena.high if toward_camera > 0 else arena.low
        ) + OVERLAY_OFFSET * toward_camera
        self._plane = list(robot.plane)
        self._pictured = bool(scene.drawn_geoms(model, robot.body).any())

    def _world(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        world = np.tile(self._lift, (len(points), 1))
        world[:, self._plane] += points
        return world

    def _next_geom(self) -> mujoco.MjvGeom:
        scene = self._renderer.scene
        if scene.ngeom >= scene.maxgeom:
            raise ValueError(f"too many overlay geoms for the scene buffer ({scene.maxgeom}); pass a larger max_geom")
        scene.ngeom += 1
        return scene.geoms[scene.ngeom - 1]

    def _draw(self, overlay: Overlay) -> None:
        world = self._world(overlay.points)
        rgba = np.asarray(overlay.rgba, dtype=np.float32)
        if isinstance(overlay, Polyline):
            for start, end in zip(world[:-1], world[1:]):
                geom = self._next_geom()
                mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, overlay.width, start, end)
        else:
            size = np.full(3, overlay.radius)
            for position in world:
                mujoco.mjv_initGeom(
                    self._next_geom(), mujoco.mjtGeom.mjGEOM_SPHERE, size, position, np.eye(3).ravel(), rgba
                )

    def render(self, overlays: Sequence[Overlay] = (), halo: bool = True) -> np.ndarray:
        """One RGB frame (height, width, 3), uint8; `halo` circles the robot so it shows at any scale,
        unless the robot brings a picture of itself (drawn-only geoms, `scene.drawn_geoms`)."""
        self._renderer.update_scene(self.physics.data.ptr, camera=self.camera)
        if halo and not self._pictured:
            overlays = [Markers(self.physics.robot_position()[None], (0.85, 0.2, 0.15, 0.25), HALO), *overlays]
        for overlay in overlays:
            self._draw(overlay)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
