"""Headless frames, overlays, videos, and the `safediff video` command."""

import imageio_ffmpeg
import numpy as np
import pytest

import envs
from envs.render import Markers, Polyline, Renderer
from envs.video import write_video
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
    count, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert count == 9  # the first observation and one frame per step
    assert "wrote" in capsys.readouterr().out
    reader = imageio_ffmpeg.read_frames(str(out))
    width, height = next(reader)["size"]
    first = np.frombuffer(next(reader), np.uint8).reshape(height, width, 3)
    assert first[:4].mean() < 80 and first[:12].max() > 180  # the caption: light text on a dark band


def test_video_command_reports_a_bad_layout(tmp_path, capsys):
    code = main(["video", "--layout", str(tmp_path / "none.json"), "--out", str(tmp_path / "v.mp4")])
    assert code == 2
    assert "none.json" in capsys.readouterr().err
