"""safediff: safe trajectory-diffusion planning (Römer et al., 2024) on the `envs` benchmark.

The planner reads the benchmark only through its public interface: the tasks, the obstacle
schedule and the robot specs of `envs`.
"""

import envs  # noqa: F401  (chooses MuJoCo's OpenGL backend before any module imports mujoco)
from safediff import threads

threads.apply_default()

__version__ = "0.1.0"  # the package's version: pyproject.toml reads it from here
