"""A thin Gymnasium wrapper over the dm_control tasks, and the `safediff/...` ids.

The observation is the task's observation dictionary flattened (`envs.flatten_observation`;
the layout is in `envs.observations`); `envs.unflatten_observation(robot, observation)` gives the
dictionary back. `info` carries `outcome` (None while the episode runs), the obstacles as arrays,
and `cost`: the safe-RL cost of the step, 1.0 if the robot touched an obstacle during it, else
0.0 (0.0 at reset), as Safety-Gymnasium's. Task options go through `gymnasium.make`'s keywords,
e.g. `gymnasium.make(id, terminate_on_collision=False, perturb={"mass": 2.0})`.
`envs.register` makes the ids `safediff/<Title>-<Scenario>-v0` of every robot it registers, and
`import envs` registers the installed plugin robots: `gymnasium.make("envs:safediff/...")` works
in a fresh interpreter.

An episode ends once (terminated, or truncated at the time limit): stepping before `reset` or
after the end raises `gymnasium.error.ResetNeeded`. The wrapped dm_control environment would
silently start a new episode instead (and report a reward of None).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from envs.observations import flatten_observation
from envs.render import Polyline, Renderer
from envs.registry import load
from envs.video import TRAIL_RGBA


class NavigationEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        robot: str,
        scenario: str,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        **task_kwargs,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._env = load(robot, scenario, task_kwargs=task_kwargs)
        self.robot = self._env.task.robot
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1 / self.robot.control_timestep)}
        self._size = (width, height)
        self._renderer: Renderer | None = None
        self._trail: list[np.ndarray] = []
        self._running = False  # between a reset and the end of its episode
        low, high = self.robot.action_bounds
        self.action_space = spaces.Box(low.astype(np.float64), high.astype(np.float64), dtype=np.float64)
        size = sum(int(np.prod(spec.shape)) for spec in self._env.observation_spec().values())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

    @property
    def dm_env(self):
        """The wrapped dm_control environment."""
        return self._env

    def _info(self, observation) -> dict[str, Any]:
        outcome = self._env.task.outcome
        return {
            "outcome": None if outcome is None else outcome.value,
            "obstacles": {k: v for k, v in observation.items() if k.startswith("obstacle_")},
            "goal": observation["goal"],
            "applied_action": self._env.task.applied_action.copy(),
            "cost": self._env.task.cost,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.task.seed(seed)
        time_step = self._env.reset()
        self._trail = [self._env.physics.robot_position()]
        self._running = True
        return flatten_observation(time_step.observation), self._info(time_step.observation)

    def step(self, action):
        if not self._running:
            outcome = self._env.task.outcome
            ended = "no episode has started" if outcome is None else f"the episode has ended ({outcome.value})"
            raise ResetNeeded(f"{ended}; call reset() before step()")
        time_step = self._env.step(action)
        self._trail.append(self._env.physics.robot_position())
        outcome = self._env.task.outcome
        terminated = outcome is not None and outcome.value != "timeout"
        truncated = outcome is not None and outcome.value == "timeout"
        self._running = not (terminated or truncated)
        return (
            flatten_observation(time_step.observation),
            float(time_step.reward),
            terminated,
            truncated,
            self._info(time_step.observation),
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = Renderer(self._env.physics, *self._size)
        return self._renderer.render([Polyline(np.array(self._trail), TRAIL_RGBA, 2.5)])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
