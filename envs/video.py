"""Rollout videos: an episode's frames with the robot's trail (recorded live, or drawn again from
snapshots of an episode run elsewhere), captions, writing them with mediapy and reading them back.

Writing and reading use the ffmpeg program in the imageio-ffmpeg wheel, so neither needs a system
ffmpeg (`mediapy.read_video` does: docs/benchmark.md, "Videos").
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import imageio_ffmpeg
import numpy as np
from PIL import Image, ImageDraw, ImageFont
from tqdm import tqdm

from envs.files import write_atomically
from envs.navigation import Outcome
from envs.render import Overlay, Polyline, Renderer

if TYPE_CHECKING:
    from dm_control.rl import control

TRAIL_RGBA = (0.15, 0.15, 0.15, 0.9)  # dark: the executed plan is red
CAPTION_BAND = (20, 20, 20)
CAPTION_TEXT = (255, 255, 255)


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: float, crf: float | None = None) -> Path:
    """Encode `frames` to `path`, MP4 (H.264) or GIF by its suffix; written to a temporary file
    first, so a failure leaves no half video. `crf`: H.264's constant rate factor, higher for a
    smaller file (None: mediapy's default)."""
    import mediapy  # here, not at the top: it takes most of a second to import

    path = Path(path)
    if len(frames) == 0:
        raise ValueError("no frames to write")
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    codec = "gif" if path.suffix.lower() == ".gif" else "h264"
    quality = {} if crf is None or codec == "gif" else {"crf": crf}
    return write_atomically(
        path, lambda partial: mediapy.write_video(partial, list(frames), fps=fps, codec=codec, **quality)
    )


def read(path: str | Path) -> np.ndarray:
    """The frames of an MP4 or GIF video, (T, H, W, 3) uint8 RGB, read with imageio-ffmpeg's own
    ffmpeg: `mediapy.read_video` fails with it and needs a system ffmpeg."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no video at {path}")
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    width, height = next(reader)["size"]
    frames = [np.frombuffer(frame, dtype=np.uint8).reshape(height, width, 3) for frame in reader]
    if not frames:
        raise ValueError(f"{path} holds no frames")
    return np.stack(frames)


class _Film:
    """Frames of one episode: the scene, the robot's trail so far and the caller's overlays."""

    def __init__(self, renderer: Renderer):
        self.renderer, self.trail = renderer, []

    def shoot(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        self.trail.append(self.renderer.physics.robot_position())
        return self.renderer.render([Polyline(np.array(self.trail), TRAIL_RGBA, 2.5), *overlays])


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
    frames = []
    limit = task.max_steps if max_steps is None else min(max_steps, task.max_steps)
    extra = overlays or (lambda: ())
    with (
        Renderer(physics, width, height) as renderer,
        tqdm(total=limit, desc="episode", unit="step", disable=not progress) as bar,
    ):
        film = _Film(renderer)
        frames.append(film.shoot(extra()))
        for _ in range(limit):
            time_step = env.step(policy(time_step.observation))
            frames.append(film.shoot(extra()))
            bar.update()
            if time_step.last():
                break
    return frames, task.outcome


def replay_episode(
    env: control.Environment,
    snapshots: Sequence[np.ndarray],
    width: int = 640,
    height: int = 480,
    overlays: Sequence[Sequence[Overlay]] = (),
    progress: bool = True,
    description: str = "video",
) -> list[np.ndarray]:
    """Frames of an episode drawn again from its `NavigationPhysics.snapshot()`s, one per control
    step, without simulating: `env` is reset to the episode's layout (load it with the episode's
    seed) and each snapshot restored in turn; `overlays[i]` is drawn on frame i."""
    env.reset()
    frames = []
    with Renderer(env.physics, width, height) as renderer:
        film = _Film(renderer)
        for i, snapshot in enumerate(tqdm(snapshots, desc=description, unit="frame", disable=not progress)):
            env.physics.restore(snapshot)
            frames.append(film.shoot(overlays[i] if i < len(overlays) else ()))
    return frames


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """`frame` with `text` on a dark band along its top edge, sized to the frame."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=max(10, frame.shape[0] // 24))
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    margin = max(2, (bottom - top) // 3)
    band = bottom + 2 * margin
    draw.rectangle((0, 0, frame.shape[1], band), fill=CAPTION_BAND)
    draw.text((margin, margin), text, font=font, fill=CAPTION_TEXT)
    return np.asarray(image)


RUNNING = "running"  # a frame's caption before the episode's outcome


def episode_captions(frames: int, label: str, seed: int, ending: str) -> list[str]:
    """The caption of each of an episode's `frames`: what ran (`label`), its seed, the frame's control step
    and what is known at that frame: running, and how it ended (`ending`) at the step it ended (the last)."""
    ending = ending.replace("_", " ")
    return [f"{label} | seed {seed} | step {k} | {ending if k == frames - 1 else RUNNING}" for k in range(frames)]


def caption_episode(frames: Sequence[np.ndarray], label: str, seed: int, ending: str) -> list[np.ndarray]:
    """An episode's frames, each with its caption (`episode_captions`)."""
    return [caption(frame, text) for frame, text in zip(frames, episode_captions(len(frames), label, seed, ending))]
