"""Rendering backends (`envs._gl`): an unknown or unusable `MUJOCO_GL` still gives help, and says what
to set or install."""

import ctypes.util
import os
import subprocess
import sys

import pytest

from envs import _gl


def _safediff(*arguments: str, gl: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "MUJOCO_GL": gl}
    return subprocess.run(
        [sys.executable, "-m", "safediff", *arguments], env=environment, capture_output=True, text=True, timeout=120
    )


def test_an_unknown_backend_still_gives_help_and_says_what_to_set():
    assert _safediff("--help", gl="bogus").returncode == 0
    video = _safediff("video", "--steps", "1", "--out", "never.mp4", gl="bogus")
    assert (
        video.returncode == 2
        and "MUJOCO_GL='bogus' is not a MuJoCo backend" in video.stderr
        and "Traceback" not in video.stderr
    )


@pytest.mark.skipif(bool(ctypes.util.find_library("OSMesa")), reason="libOSMesa is installed here")
def test_osmesa_without_its_library_still_gives_help():
    result = _safediff("--help", gl="osmesa")
    assert result.returncode == 0 and "usage: safediff" in result.stdout


def test_a_missing_library_is_named_with_how_to_get_it():
    assert "apt-get install libosmesa6" in _gl.problem_with("osmesa", find_library=lambda name: None)
    assert "libEGL" in _gl.problem_with("egl", find_library=lambda name: None if name == "EGL" else name)
    assert _gl.problem_with("egl", find_library=lambda name: name) is None
