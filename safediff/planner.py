"""Safe receding-horizon planning with a trajectory diffusion model (paper Algorithm 2).

At every control step, for every episode at once, B plans are denoised: each step takes the
DDPM posterior mean of the U-Net's prediction, moves it up the value model's gradient
(eq. 18: mean + s * Sigma_k * grad V, for `guide_steps` steps, not in the last
`unguided_last` steps), samples, sets the first state to the current state and projects the
rest of the plan out of the unsafe regions (Algorithm 1, `safediff.projection`). After the
first control step, the previous plans are shifted by one step, noised to level K~ and
denoised K~ steps (warm start). The plan of highest predicted value among the safe ones is
executed: its first action (states-actions kind) or the inverse dynamics of its first two
states (states kind).

The planner reads the benchmark only through observations and the robot's spec: the
obstacles' future comes from their current positions, velocities and sizes, with the
benchmark's constant-velocity-and-bounce motion (`envs.ObstacleSchedule`).
"""

from __future__ import annotations

import functools
import hashlib
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

import envs
from envs import Obstacle, ObstacleSchedule, RobotSpec
from safediff.checkpoint import Checkpoint, channels, checkpoint_name
from safediff.config import TRAJECTORY_KINDS
from safediff.diffusion import NoiseSchedule
from safediff.projection import Regions, project, signed_distance


@dataclass(frozen=True)
class PlannerConfig:
    batch: int = 16  # B, plans per episode
    scale: float = 100.0  # s, guidance scale
    guide_steps: int = 1  # the reference: 2; 1 was measured as good and costs half (README, "Speed")
    unguided_last: int = 2  # no guidance in the last denoising steps
    scale_by_variance: bool = True
    warm_start: int = 3  # K~, denoising steps after the first control step (the reference: 10; measured, README); 0 plans from noise every step
    guidance: bool = True
    projection: bool = True  # False is the Diffuser baseline
    margin: float = 0.2  # m, safety distance added to the robot's radius
    iterations: int = 10  # projection passes where enlarged regions overlap
    consistent_velocities: bool = True  # move velocities with the projected positions
    trace: bool = True  # run the networks as traced TorchScript: the same numbers, less per-call overhead on CPU

    def __post_init__(self) -> None:
        for name in ("scale", "margin"):  # s = 100 and s = 100.0 are one setting, in results files too
            object.__setattr__(self, name, float(getattr(self, name)))

    def check(self, diffusion_steps: int) -> None:
        limits = {
            "batch": (self.batch, 1, 4096),
            "guide_steps": (self.guide_steps, 0, 100),
            "warm_start": (self.warm_start, 0, diffusion_steps),
            "unguided_last": (self.unguided_last, 0, diffusion_steps),
            "iterations": (self.iterations, 1, 1000),
        }
        for name, (value, low, high) in limits.items():
            if not (low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}], got {value}")
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise ValueError(f"scale must be a finite number >= 0, got {self.scale}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {self.margin}")


@dataclass
class Models:
    """The networks a planner needs, from one checkpoint folder."""

    robot: RobotSpec
    trajectory: str
    diffusion: Checkpoint
    value: Checkpoint
    inverse_dynamics: Checkpoint | None
    diffusion_path: Path

    @classmethod
    def load(cls, folder: str | Path, robot: str, trajectory: str = "states") -> Models:
        if trajectory not in TRAJECTORY_KINDS:
            raise ValueError(f"unknown trajectory kind {trajectory!r}; valid kinds: {list(TRAJECTORY_KINDS)}")
        folder = Path(folder)
        diffusion = Checkpoint.load(folder / f"{checkpoint_name('diffusion', trajectory)}.pt", kind="diffusion", robot=robot, trajectory=trajectory)
        value = Checkpoint.load(folder / "value.pt", kind="value", robot=robot, horizon=diffusion.horizon)
        inverse = Checkpoint.load(folder / "inverse-dynamics.pt", kind="inverse-dynamics", robot=robot) if trajectory == "states" else None
        return cls(envs.robot_spec(robot), trajectory, diffusion, value, inverse, folder / f"{checkpoint_name('diffusion', trajectory)}.pt")

    @functools.cached_property
    def fingerprint(self) -> str:
        """Identifies the weights, so results can say which models made them."""
        digest = hashlib.sha256()
        for checkpoint in (self.diffusion, self.value, self.inverse_dynamics):
            if checkpoint is not None:
                for name, tensor in sorted(checkpoint.weights.items()):
                    digest.update(name.encode())
                    digest.update(tensor.detach().cpu().numpy().tobytes())
        return digest.hexdigest()[:16]

    @property
    def horizon(self) -> int:
        return self.diffusion.horizon


@dataclass
class PlanRecord:
    """What the last control step planned, per active episode, in physical units."""

    plans: np.ndarray  # (E, B, H, channels): states, then actions for the states-actions kind
    values: np.ndarray  # (E, B) predicted value of each plan
    chosen: np.ndarray  # (E,) index of the executed plan
    unsafe: np.ndarray  # (E, B) plans that projection could not make safe
    clearance_before: np.ndarray  # (E, B) min distance of planned positions to obstacles before the last projection, m
    clearance_after: np.ndarray  # (E, B) the same after it
    timings: dict[str, float] = field(default_factory=dict)  # seconds per part of the control step


def schedule_from_observation(observation, arena: float) -> ObstacleSchedule:
    """The obstacles' future from what the robot sees now (time 0 is now)."""
    mask = observation["obstacle_mask"] > 0
    obstacles = [
        Obstacle("box" if is_box else "circle", tuple(p), tuple(s), tuple(v))
        for p, s, v, is_box in zip(
            observation["obstacle_position"][mask], observation["obstacle_size"][mask], observation["obstacle_velocity"][mask], observation["obstacle_is_box"][mask] > 0
        )
    ]
    return ObstacleSchedule(obstacles, arena)


class Planner:
    """Plans for E episodes at once; `act(observations, episodes)` gives one action each."""

    def __init__(self, models: Models, config: PlannerConfig = PlannerConfig(), seeds: list[int] = (0,)):
        self.schedule = NoiseSchedule(models.diffusion.diffusion)
        config.check(self.schedule.steps)
        self.models, self.config, self.robot = models, config, models.robot
        robot = self.robot
        self.state_dim = robot.state_dim
        self.channels = channels(robot, models.trajectory)
        example = (torch.zeros(config.batch, models.horizon, self.channels), torch.zeros(config.batch, dtype=torch.long))
        states, goals = example[0][..., : self.state_dim], torch.zeros(config.batch, 2)
        self.unet = self._prepare(models.diffusion.network(), example, freeze=True)
        self.value = self._prepare(models.value.network(), (states, goals, example[1]), freeze=False)  # guidance differentiates it
        self.inverse = self._prepare(models.inverse_dynamics.network(), (states[:, 0], states[:, 0]), freeze=True) if models.inverse_dynamics else None
        self.normaliser = models.diffusion.normaliser
        # Actions come from the diffusion model (states-actions) or the inverse dynamics, each in its own checkpoint's scaling.
        self.action_normaliser = (models.inverse_dynamics or models.diffusion).normaliser
        self.goal_scale = models.value.extra["goal_scale"]
        self.position = list(robot.position_indices)
        joints = [robot.state[i].joint for i in self.position]
        self.velocity = [next(i for i, c in enumerate(robot.state) if c.joint == j and c.quantity == "velocity") for j in joints]
        self.position_bound = torch.tensor([robot.state[i].bound for i in self.position])
        self.velocity_bound = torch.tensor([robot.state[i].bound for i in self.velocity])
        matrix = robot.actions.matrix
        self._action_set = tuple(torch.as_tensor(v, dtype=torch.float32) for v in (matrix, np.linalg.inv(matrix), robot.actions.low, robot.actions.high))
        self.generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]
        self.previous: list[torch.Tensor | None] = [None] * len(seeds)
        self.last: PlanRecord | None = None

    def _prepare(self, network: torch.nn.Module, example: tuple, freeze: bool) -> torch.nn.Module:
        """Evaluation mode, no parameter gradients, and traced when the config asks for it."""
        network = network.eval().requires_grad_(False)
        if not self.config.trace:
            return network
        with torch.no_grad(), warnings.catch_warnings():
            # TorchScript is deprecated for torch.compile, which was measured slower here (README, "Speed").
            warnings.filterwarnings("ignore", ".*torch.jit.*deprecated", DeprecationWarning)
            warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)  # GroupNorm's batch-size check, constant here
            traced = torch.jit.trace(network, example)
            return torch.jit.freeze(traced) if freeze else traced

    # --- pieces of one denoising step ------------------------------------------------------------

    def _noise(self, episodes: list[int], shape: tuple[int, ...]) -> torch.Tensor:
        """Standard normal noise from each episode's own generator, so batching does not change it."""
        return torch.cat([torch.randn(shape, generator=self.generators[e]) for e in episodes])

    def _guide(self, mean: torch.Tensor, goals: torch.Tensor, steps: torch.Tensor, log_variance: torch.Tensor) -> torch.Tensor:
        for _ in range(self.config.guide_steps):
            with torch.enable_grad():
                point = mean.detach().requires_grad_(True)
                value = self.value(point[..., : self.state_dim], goals, steps)
                (gradient,) = torch.autograd.grad(value.sum(), point)
            if self.config.scale_by_variance:
                gradient = gradient * log_variance.exp()
            mean = mean + self.config.scale * gradient
        return mean

    def _project(self, x: torch.Tensor, regions: Regions | None, episodes: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Project plans (E*B, H, C) in place of their normalised positions; returns them and `unsafe` (E, B)."""
        unsafe = torch.zeros(episodes, self.config.batch, dtype=torch.bool)
        if self.models.trajectory == "states-actions":
            x = x.clone()
            x[..., self.state_dim :] = self._project_actions(x[..., self.state_dim :])
        if regions is None:
            return x, unsafe
        shape = (episodes, self.config.batch, x.shape[1], 2)
        metres = (x[..., self.position] * self.position_bound).reshape(shape)
        moved, inside = project(metres[:, :, 1:], regions, self.config.iterations)
        shift = torch.cat([torch.zeros_like(moved[:, :, :1]), moved - metres[:, :, 1:]], dim=2)
        x = x.clone()
        x[..., self.position] = ((metres + shift) / self.position_bound).reshape(-1, x.shape[1], 2)
        if self.config.consistent_velocities:
            dt = self.robot.control_timestep
            padded = torch.cat([shift, shift[:, :, -1:]], dim=2)
            velocity_shift = (padded[:, :, 2:] - padded[:, :, :-2]) / (2 * dt)
            velocity_shift = torch.cat([torch.zeros_like(shift[:, :, :1]), velocity_shift], dim=2)
            x[..., self.velocity] = x[..., self.velocity] + (velocity_shift / self.velocity_bound).reshape(-1, x.shape[1], 2)
        return x, inside.any(dim=-1)

    def _project_actions(self, normalised: torch.Tensor) -> torch.Tensor:
        """`envs.ActionSet.project` in torch: clip in the set's rotated coordinates."""
        matrix, inverse, low, high = self._action_set
        rotated = torch.clamp(self.action_normaliser.unnormalise(normalised, "action") @ matrix.T, low, high)
        return self.action_normaliser.normalise(rotated @ inverse.T, "action")

    def _fix_first_state(self, x: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        x = x.clone()
        x[:, 0, : self.state_dim] = states
        return x

    # --- one control step ------------------------------------------------------------------------

    def act(self, observations: list, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order)."""
        episodes = list(range(len(self.generators))) if episodes is None else list(episodes)
        config, schedule, count, batch = self.config, self.schedule, len(episodes), self.config.batch
        horizon, channels = self.models.horizon, self.channels
        timings = dict.fromkeys(("denoiser", "guidance", "projection", "selection", "setup"), 0.0)
        clock = time.perf_counter()
        states = np.stack([o["state"] for o in observations])
        states_n = torch.as_tensor(self.normaliser.normalise(states, "state"), dtype=torch.float32).repeat_interleave(batch, 0)
        goals = torch.as_tensor(np.stack([o["goal"] for o in observations]) * self.goal_scale, dtype=torch.float32).repeat_interleave(batch, 0)
        regions = None
        if any(o["obstacle_mask"].any() for o in observations):
            schedules = [schedule_from_observation(o, self.robot.arena) for o in observations]
            times = np.tile(np.arange(1, horizon) * self.robot.control_timestep, (count, 1))  # the first state stays
            regions = Regions.from_schedules(schedules, times, self.robot.radius + config.margin)
        warm = [self.previous[e] for e in episodes]
        if config.warm_start and all(w is not None for w in warm):
            shifted = torch.cat([shift_plans(w) for w in warm])
            levels = config.warm_start
            x = schedule.noise(shifted, torch.full((count * batch,), levels - 1), self._noise(episodes, (batch, horizon, channels)))
        else:
            levels = schedule.steps
            x = self._noise(episodes, (batch, horizon, channels))
        x = self._fix_first_state(x, states_n)
        timings["setup"] += time.perf_counter() - clock
        unsafe = torch.zeros(count, batch, dtype=torch.bool)
        before = None
        for k in reversed(range(levels)):
            clock = time.perf_counter()
            steps = torch.full((count * batch,), k)
            with torch.no_grad():
                x0 = schedule.predicted_x0(x, steps, self.unet(x, steps))
                mean, log_variance = schedule.posterior(x0, x, steps)
            timings["denoiser"] += time.perf_counter() - clock
            clock = time.perf_counter()
            if config.guidance and config.guide_steps and k >= config.unguided_last:
                mean = self._guide(mean, goals, steps.clamp(max=max(k - 1, 0)), log_variance)
            timings["guidance"] += time.perf_counter() - clock
            clock = time.perf_counter()
            x = mean if k == 0 else mean + (0.5 * log_variance).exp() * self._noise(episodes, (batch, horizon, channels))
            x = self._fix_first_state(x, states_n)
            before = x
            if config.projection:
                x, unsafe = self._project(x, regions, count)
            timings["projection"] += time.perf_counter() - clock
        clock = time.perf_counter()
        with torch.no_grad():
            values = self.value(x[..., : self.state_dim], goals, torch.zeros(count * batch, dtype=torch.long)).reshape(count, batch)
        ranked = values.masked_fill(unsafe, float("-inf"))
        ranked = torch.where(unsafe.all(dim=1, keepdim=True), values, ranked)
        chosen = ranked.argmax(dim=1)
        plans = x.reshape(count, batch, horizon, channels)
        if self.models.trajectory == "states-actions":
            first_actions = x[:, 0, self.state_dim :]
        else:
            # For every plan, not only the chosen ones: a matrix product's rounding depends on its
            # number of rows, and E rows here against 1 alone would make batched evaluation differ.
            with torch.no_grad():
                first_actions = self.inverse(x[:, 0, : self.state_dim], x[:, 1, : self.state_dim])
        best = first_actions.reshape(count, batch, -1)[torch.arange(count), chosen]
        actions = self.robot.actions.project(self.action_normaliser.unnormalise(best.double(), "action").numpy())
        for i, e in enumerate(episodes):
            self.previous[e] = plans[i]
        timings["selection"] += time.perf_counter() - clock
        self.last = self._record(plans, before.reshape(count, batch, horizon, channels), values, chosen, unsafe, regions, timings)
        return actions

    def _record(self, plans, before, values, chosen, unsafe, regions, timings) -> PlanRecord:
        physical = self._physical(plans)
        clearance = lambda p: self._clearance(self._physical(p), regions)  # noqa: E731
        return PlanRecord(physical, values.numpy(), chosen.numpy(), unsafe.numpy(), clearance(before), clearance(plans), timings)

    def _physical(self, plans: torch.Tensor) -> np.ndarray:
        states = self.normaliser.unnormalise(plans[..., : self.state_dim].double(), "state")
        if self.models.trajectory == "states-actions":
            states = torch.cat([states, self.action_normaliser.unnormalise(plans[..., self.state_dim :].double(), "action")], dim=-1)
        return states.numpy()

    def _clearance(self, physical: np.ndarray, regions: Regions | None) -> np.ndarray:
        """Smallest distance from the robot's planned body (t >= 1) to a bare obstacle, per plan."""
        if regions is None:
            return np.full(physical.shape[:2], np.inf)
        points = torch.as_tensor(physical[:, :, 1:, self.position], dtype=torch.float32)
        bare = regions.shrunk(self.robot.radius + self.config.margin)
        distance = signed_distance(points, bare).min(dim=-1).values.min(dim=-1).values - self.robot.radius
        return distance.numpy()

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget the warm-start plans (a new episode)."""
        for e in range(len(self.previous)) if episodes is None else episodes:
            self.previous[e] = None


def shift_plans(plans: torch.Tensor) -> torch.Tensor:
    """Warm start: drop each plan's first step (now executed) and repeat its last one."""
    return torch.cat([plans[:, 1:], plans[:, -1:]], dim=1)


class Policy:
    """One episode's planner, for use from Python: `policy.act(observation) -> action`.

    `policy.last` holds the last batch of plans, the chosen index and the timings.
    """

    def __init__(self, models: Models, config: PlannerConfig = PlannerConfig(), seed: int = 0):
        self.planner = Planner(models, config, [seed])

    def act(self, observation) -> np.ndarray:
        return self.planner.act([observation])[0]

    def reset(self) -> None:
        self.planner.reset()

    @property
    def last(self) -> PlanRecord | None:
        return self.planner.last
