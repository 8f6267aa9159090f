"""Rollout videos: record an episode's frames with the robot's trail, and write them with mediapy.

mediapy needs an ffmpeg program; the one in the imageio-ffmpeg wheel is used, so no system
ffmpeg is needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import imageio_ffmpeg
import mediapy
import numpy as np
from dm_control.rl import control
from tqdm import tqdm

from envs.files import write_atomically
from envs.navigation import Outcome
from envs.render import Overlay, Polyline, Renderer

TRAIL_RGBA = (0.85, 0.2, 0.15, 0.9)


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: float) -> Path:
    """Encode `frames` to `path`, MP4 (H.264) or GIF by its suffix; written to a temporary file
    first, so a failure leaves no half video."""
    path = Path(path)
    if len(frames) == 0:
        raise ValueError("no frames to write")
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    codec = "gif" if path.suffix.lower() == ".gif" else "h264"
    return write_atomically(path, lambda partial: mediapy.write_video(partial, list(frames), fps=fps, codec=codec))


def record_episode(
    env: control.Environment,
    policy: Callable,
    width: int = 640,
    height: int = 480,
    max_steps: int | None = None,
    overlays: Callable[[], Sequence[Overlay]] | None = None,
    progress: bool = True,
) -> tuple[list[np.ndarray], Outcome | None]:
    """Run one episode with `policy(observation) -> action`, rendering a frame per control step.

    `overlays()` is asked for extra lines and points before each frame (a planner's plans).
    Returns the frames and the episode's outcome (None when `max_steps` stopped it first).
    """
    physics, task = env.physics, env.task
    time_step = env.reset()
    trail = [physics.robot_position()]
    frames = []
    limit = task.max_steps if max_steps is None else min(max_steps, task.max_steps)
    with (
        Renderer(physics, width, height) as renderer,
        tqdm(total=limit, desc="episode", unit="step", disable=not progress) as bar,
    ):

        def frame() -> np.ndarray:
            extra = list(overlays()) if overlays else []
            return renderer.render([Polyline(np.array(trail), TRAIL_RGBA, 0.015), *extra])

        frames.append(frame())
        for _ in range(limit):
            time_step = env.step(policy(time_step.observation))
            trail.append(physics.robot_position())
            frames.append(frame())
            bar.update()
            if time_step.last():
                break
    return frames, task.outcome
