"""The robots' MJCF files, one folder per robot, each with a scene that includes the robot.

Shipped as package data so that a non-editable install finds them.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent


def path(relative: str) -> Path:
    """Absolute path of an MJCF file given relative to this folder, e.g. ``point_mass/scene.xml``."""
    resolved = ROOT / relative
    if not resolved.is_file():
        available = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("*/*.xml"))
        raise FileNotFoundError(f"no MJCF file {relative!r} in {ROOT}; available: {available}")
    return resolved
