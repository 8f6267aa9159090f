"""The built-in robots' MJCF files, one folder per robot, each with a scene that includes the robot.

Shipped as package data so that a non-editable install finds them.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent
