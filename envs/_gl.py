"""Chooses MuJoCo's OpenGL backend for headless rendering; imported before mujoco.

MuJoCo and dm_control read `MUJOCO_GL` once, when first imported, and fail at import (not
when rendering) if the backend is unknown or its library is missing: every command would
break, `--help` included. So the choice is checked here first, against the libraries the
backend loads. A user's own setting wins; otherwise EGL is used where its libraries are
found, then OSMesa. When the backend cannot work, MuJoCo is imported with rendering
disabled and `BACKEND_PROBLEM` says, when a frame is first asked for, what is missing and
how to get it; everything that does not render works as usual.
"""

import ctypes.util
import os
import sys
from typing import Callable

# The shared libraries each headless backend loads (through PyOpenGL), and how to get them.
LIBRARIES = {
    "egl": (("EGL", "GL"), "apt-get install libegl1 libgl1"),
    "osmesa": (("OSMesa",), "apt-get install libosmesa6"),
}
DISABLED = ("disable", "disabled", "off", "false", "0")
OTHER_BACKENDS = ("glfw", "glx", "enable", "enabled", "on", "true", "1", "cgl", "wgl")  # checked by MuJoCo itself
INSTALL_HELP = (
    "install EGL (Debian/Ubuntu: apt-get install libegl1 libgl1) or OSMesa (apt-get install libosmesa6), "
    "or set MUJOCO_GL=egl or MUJOCO_GL=osmesa where one of them works"
)


def problem_with(backend: str, find_library: Callable[[str], str | None] = ctypes.util.find_library) -> str | None:
    """Why `backend` (a MUJOCO_GL value) cannot render here, or None when it may."""
    name = backend.lower().strip()
    if name in LIBRARIES:
        libraries, install = LIBRARIES[name]
        missing = [f"lib{library}" for library in libraries if not find_library(library)]
        if missing:
            return (
                f"MUJOCO_GL={backend} needs {', '.join(missing)}, which is not installed ({install}); "
                "or set MUJOCO_GL to another backend"
            )
        return None
    if name in OTHER_BACKENDS:
        return None
    if name in DISABLED:
        return f"rendering is disabled (MUJOCO_GL={backend}); unset it or set MUJOCO_GL=egl or osmesa"
    return (
        f"MUJOCO_GL={backend!r} is not a MuJoCo backend; use egl or osmesa (headless) or glfw (a window), or unset it"
    )


def _choose_backend() -> tuple[str | None, str | None]:
    """The backend MuJoCo will use, and why it cannot render (None when it can)."""
    requested = os.environ.get("MUJOCO_GL")
    if not requested:
        if not sys.platform.startswith("linux"):
            return None, None
        for backend in LIBRARIES:
            if problem_with(backend) is None:
                os.environ["MUJOCO_GL"] = backend
                return backend, None
        os.environ["MUJOCO_GL"] = "disable"
        return None, f"no headless OpenGL backend for MuJoCo: {INSTALL_HELP}"
    problem = problem_with(requested)
    if problem is not None:
        os.environ["MUJOCO_GL"] = "disable"  # so that importing mujoco and dm_control succeeds
    return requested, problem


class RenderingUnavailable(RuntimeError):
    """No OpenGL backend could start: the machine lacks EGL or OSMesa (`BACKEND_PROBLEM` says what)."""


BACKEND, BACKEND_PROBLEM = _choose_backend()
