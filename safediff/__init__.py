"""safediff: safe trajectory-diffusion planning (Römer et al., 2024) on the `envs` benchmark.

The planner reads the benchmark only through its public interface: the tasks, the obstacle
schedule and the robot specs of `envs`. Importing this package imports nothing else, so that the
command line answers at once; every module of it that uses MuJoCo imports `envs` first, which chooses
MuJoCo's OpenGL backend before mujoco is imported.
"""

from safediff import threads

threads.apply_default()

__version__ = "0.1.0"  # the package's version: pyproject.toml reads it from here
