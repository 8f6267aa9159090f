"""Headless frames (the quadrotor's pitch shows in them), overlays, videos, and the `safediff video` command."""

import shutil

import imageio_ffmpeg
import numpy as np
import pytest

import envs
from envs import Layout, ObstacleSchedule
from envs.render import Markers, Polyline, Renderer
from envs.video import RUNNING, episode_captions, read, write_video
from safediff.cli import main


def test_frames_have_the_requested_shape_and_show_the_scene(robot_name):
    env = envs.load(robot_name, "dynamic", task_kwargs={"random": 0})
    env.reset()
    with Renderer(env.physics, 320, 240) as renderer:
        frame = renderer.render()
        plan = np.stack([np.linspace(-4, 4, 30), np.linspace(-4, 4, 30)], axis=1)
        drawn = renderer.render([Polyline(plan, (0, 0, 1, 1), 4.0), Markers(plan[:1], (1, 0, 0, 1), 0.2)])
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20  # not blank: floor, border, obstacles, goal
    assert np.mean(np.any(drawn != frame, axis=-1)) > 0.005  # the overlay shows


def test_odd_frame_sizes_are_refused():
    env = envs.load("point_mass", "empty", task_kwargs={"random": 0})
    with pytest.raises(ValueError, match="even"):
        Renderer(env.physics, 321, 240)


def test_a_written_video_has_every_frame(tmp_path):
    frames = [np.full((64, 96, 3), 20 * i, dtype=np.uint8) for i in range(7)]
    path = write_video(tmp_path / "clip.mp4", frames, fps=10)
    count, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert count == 7
    assert not list(tmp_path.glob(".*partial*"))


def test_video_command_records_an_episode(tmp_path, capsys):
    out = tmp_path / "random.mp4"
    code = main(
        [
            "video",
            "--robot",
            "quadrotor2d",
            "--scenario",
            "dynamic",
            "--policy",
            "random",
            "--steps",
            "8",
            "--width",
            "160",
            "--height",
            "120",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert "wrote" in capsys.readouterr().out
    frames = read(out)
    assert frames.shape == (9, 120, 160, 3) and frames.dtype == np.uint8  # the first observation, one frame a step
    assert frames[0, :4].mean() < 80 and frames[0, :12].max() > 180  # the caption: light text on a dark band
    if shutil.which("ffmpeg"):  # mediapy reads it too where a system ffmpeg is on PATH (docs/benchmark.md)
        import mediapy

        mediapy.set_ffmpeg("ffmpeg")
        assert mediapy.read_video(out).shape == frames.shape


def test_reading_a_video_that_is_not_there_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="none.mp4"):
        read(tmp_path / "none.mp4")


def test_a_caption_says_running_until_the_step_the_episode_ends():
    captions = episode_captions(4, "feasible", 3, "out_of_bounds")
    assert [c.rsplit(" | ", 1)[1] for c in captions] == [RUNNING, RUNNING, RUNNING, "out of bounds"]
    assert captions[1] == "feasible | seed 3 | step 1 | running"


def test_video_command_reports_a_bad_layout(tmp_path, capsys):
    code = main(["video", "--layout", str(tmp_path / "none.json"), "--out", str(tmp_path / "v.mp4")])
    assert code == 2
    assert "none.json" in capsys.readouterr().err


def _robot_pixels(pitch: float) -> np.ndarray:
    """Where a 480x360 frame of the quadrotor at the arena's centre, pitched by `pitch`, differs
    from one without it (moved to a corner): the pixel coordinates (row, column) of the robot."""
    env = envs.load(
        "quadrotor2d", "empty", task_kwargs={"layout": Layout(ObstacleSchedule([]), (0.0, 0.0), (4.0, 4.0))}
    )
    env.reset()
    frames = []
    with Renderer(env.physics, 480, 360) as renderer:
        for position in ((0.0, 0.0), (-4.0, -4.0)):
            state = env.physics.robot_state()
            state[[0, 2, 4, 5]] = *position, np.sin(pitch), np.cos(pitch)
            env.physics.set_robot_state(state)
            env.physics.forward()
            frames.append(renderer.render().astype(int))
    changed = np.abs(frames[0] - frames[1]).sum(-1) > 30
    rows, columns = np.nonzero(changed[130:230, 190:290])  # 50 px (1.5 m) around the centre
    return np.stack([rows, columns], axis=1)


@pytest.mark.parametrize("pitch", [0.0, 0.6, -1.0])
def test_the_quadrotors_pitch_shows_in_its_frame(pitch):
    """The robot's pixels form a bar (its arm) along its pitch, not a disc."""
    pixels = _robot_pixels(pitch)
    assert len(pixels) > 50
    values, vectors = np.linalg.eigh(np.cov(pixels.T))
    assert values[1] > 4 * values[0]
    row, column = vectors[:, 1]
    drawn = np.arctan2(-row, column)  # rows grow downwards
    assert abs(np.angle(np.exp(2j * (drawn - pitch)))) / 2 < 0.15  # a bar has no head: modulo pi
