"""Chooses MuJoCo's OpenGL backend for headless rendering; imported before mujoco.

MuJoCo and dm_control read `MUJOCO_GL` once, when first imported. A user's own setting
wins; otherwise EGL is used where its library is found, then OSMesa. When neither is
found, nothing is set and `BACKEND_HELP` says what to install if rendering is asked for.
"""

import ctypes.util
import os
import sys

BACKEND_HELP = (
    "no headless OpenGL backend for MuJoCo: install EGL (Debian/Ubuntu: apt-get install libegl1) "
    "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL to a backend that works here (egl, osmesa, glfw)"
)


def _choose_backend() -> str | None:
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if not sys.platform.startswith("linux"):
        return None
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None


BACKEND = _choose_backend()
