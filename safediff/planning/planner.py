"""Safe receding-horizon planning with a trajectory diffusion model (paper Algorithm 2), batched.

At every control step, for every episode at once, B plans are denoised. `Planner.act` reads
as the algorithm: start from noise (or warm-start from the last plans), then at every noise
level denoise (the U-Net and the noise schedule), guide (the value gradient), sample, fix the
first state to the current one, and run the method's safety stages; finally select a plan
and decode its first action. Each stage is a small object of its own module and is timed by
name (`PlanRecord.timings`).

The planner reads the benchmark only through observations and the robot's spec: the
obstacles' future comes from their current positions, velocities and sizes, with the
benchmark's constant-velocity-and-bounce motion (`envs.ObstacleSchedule`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import torch

import envs
from safediff.checkpoint import Models, channels
from safediff.diffusion import NoiseSchedule
from safediff.planning.barrier import BarrierUpdate
from safediff.planning.config import PlannerConfig
from safediff.planning.denoising import Denoiser, EpisodeNoise, WarmStart
from safediff.planning.feasibility import MakeFeasible, RescaledActions
from safediff.planning.guidance import ValueGuidance
from safediff.planning.projection import ActionSetProjection, ProjectPositions
from safediff.planning.regions import plan_clearance, regions_over_plan
from safediff.planning.selection import FirstAction, select
from safediff.planning.step import ControlStep
from safediff.planning.timing import StageTimer


@dataclass
class PlanRecord:
    """What the last control step planned, per active episode, in physical units."""

    plans: np.ndarray  # (E, B, H, channels): states, then actions for the states-actions kind
    values: np.ndarray  # (E, B) predicted value of each plan
    chosen: np.ndarray  # (E,) index of the executed plan
    unsafe: np.ndarray  # (E, B) plans that the safety stages could not make safe
    fallback: np.ndarray  # (E,) no plan was safe: the executed one came from the fallback (selection.select)
    clearance_before: (
        np.ndarray
    )  # (E, B) min distance of planned positions to obstacles before the last safety stages, m
    clearance_after: np.ndarray  # (E, B) the same after them
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage of the control step


def prepare(network: torch.nn.Module, example: tuple, trace: bool, freeze: bool) -> torch.nn.Module:
    """Evaluation mode, no parameter gradients, and traced TorchScript when `trace`."""
    network = network.eval().requires_grad_(False)
    if not trace:
        return network
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is deprecated for torch.compile, which was measured slower here (README, "Speed").
        warnings.filterwarnings("ignore", ".*torch.jit.*deprecated", DeprecationWarning)
        warnings.filterwarnings(
            "ignore", category=torch.jit.TracerWarning
        )  # GroupNorm's batch-size check, constant here
        traced = torch.jit.trace(network, example)
        return torch.jit.freeze(traced) if freeze else traced


def episode_observations(
    robot: envs.RobotSpec, observations, episodes: Sequence[int] | None, count: int
) -> tuple[list[Mapping[str, np.ndarray]], list[int]]:
    """What the planners' `act` takes, as one observation dictionary per episode, and the episodes
    (default: all `count`, in order). `observations` is a list of the task's dictionaries or of
    flat Gymnasium observations, or an array of flat ones: (size,) for one episode, (E, size) for E."""
    if isinstance(observations, np.ndarray):
        flat = envs.unflatten_observation(robot, observations)
        observations = (
            [flat] if observations.ndim == 1 else [{k: v[i] for k, v in flat.items()} for i in range(len(observations))]
        )
    else:
        observations = [o if isinstance(o, Mapping) else _one(robot, o) for o in observations]
    episodes = list(range(count)) if episodes is None else list(episodes)
    if len(observations) != len(episodes):
        raise ValueError(f"{len(observations)} observations for {len(episodes)} episodes {episodes}: give one each")
    return observations, episodes


def _one(robot: envs.RobotSpec, flat) -> dict[str, np.ndarray]:
    if np.ndim(flat) != 1:
        raise ValueError(
            f"each item of a list of observations is one observation, a dictionary or a flat array (size,); got shape "
            f"{np.shape(flat)}: pass a batch (E, size) as one array instead of in a list"
        )
    return envs.unflatten_observation(robot, flat)


class Planner:
    """Plans for E episodes at once; `act(observations, episodes)` gives one action each.

    `observations`: the task's observation dictionaries or flat Gymnasium observations, one per
    episode (`episode_observations`)."""

    def __init__(self, models: Models, config: PlannerConfig = PlannerConfig(), seeds: list[int] = (0,)):
        self.schedule = NoiseSchedule(models.diffusion.diffusion)
        config.check(self.schedule.steps)
        self.models, self.config, self.robot = models, config, models.robot
        self.state_dim, self.channels = self.robot.state_dim, channels(self.robot, models.trajectory)
        self.shape = (config.batch, models.horizon, self.channels)
        plans, steps = torch.zeros(self.shape), torch.zeros(config.batch, dtype=torch.long)
        states, goals = plans[..., : self.state_dim], torch.zeros(config.batch, 2)
        self.unet = prepare(models.diffusion.network(), (plans, steps), config.trace, freeze=True)
        self.value = prepare(
            models.value.network(), (states, goals, steps), config.trace, freeze=False
        )  # guidance differentiates it
        inverse = models.inverse_dynamics and prepare(
            models.inverse_dynamics.network(), (states[:, 0], states[:, 0]), config.trace, freeze=True
        )
        self.normaliser = models.diffusion.normaliser
        # Actions come from the diffusion model (states-actions) or the inverse dynamics, each in
        # its own checkpoint's scaling.
        self.action_normaliser = action_normaliser = (models.inverse_dynamics or models.diffusion).normaliser
        self.goal_scale = models.value.extra["goal_scale"]

        self.noise = EpisodeNoise(seeds)
        self.warm_start = WarmStart(self.schedule, config.warm_start, len(seeds))
        self.denoiser = Denoiser(self.unet, self.schedule)
        self.guidance = ValueGuidance(self.value, self.state_dim, config)
        action_set = ActionSetProjection(self.robot, action_normaliser)
        projection = ProjectPositions(
            self.robot, config, self.normaliser, action_set if models.trajectory == "states-actions" else None
        )
        if config.method == "diffuser":
            self.safety = []
        elif config.method == "projection":
            self.safety = [projection]
        elif config.method == "cbf":
            self.safety = [BarrierUpdate(config, projection)]
        else:
            self.safety = [projection, self._feasibility(models, inverse, action_set, projection)]
        self.first_action = FirstAction(self.robot, inverse, action_normaliser)
        self.position = list(self.robot.position_indices)
        self.last: PlanRecord | None = None

    def _feasibility(
        self, models: Models, inverse, action_set: ActionSetProjection, projection: ProjectPositions
    ) -> MakeFeasible:
        if models.dynamics is None:
            raise ValueError(
                f"method {self.config.method!r} needs a forward dynamics model: train one with `safediff train "
                "dynamics` and load the models with dynamics=True"
            )
        scaling = models.dynamics.normaliser
        if not scaling.matches(self.normaliser, ("state",)):
            raise ValueError(
                "the forward dynamics model was trained with another normalisation of the states than the diffusion "
                "model"
            )
        states, actions = (
            torch.zeros(self.config.batch, self.state_dim),
            torch.zeros(self.config.batch, self.robot.action_dim),
        )
        dynamics = prepare(models.dynamics.network(), (states, actions), self.config.trace, freeze=True)
        if not scaling.matches(self.action_normaliser, ("action",)):
            dynamics = RescaledActions(dynamics, self.action_normaliser, scaling)
        return MakeFeasible(self.robot, self.config, dynamics, inverse, action_set, projection)

    def _control_step(self, observations: list, episodes: list[int]) -> ControlStep:
        batch = self.config.batch
        states = torch.as_tensor(
            self.normaliser.normalise(np.stack([o["state"] for o in observations]), "state"), dtype=torch.float32
        )
        goals = torch.as_tensor(np.stack([o["goal"] for o in observations]) * self.goal_scale, dtype=torch.float32)
        regions = regions_over_plan(
            observations,
            self.robot.arena,
            self.robot.control_timestep,
            self.models.horizon,
            self.robot.radius + self.config.margin,
        )
        return ControlStep(
            episodes,
            batch,
            states.repeat_interleave(batch, 0),
            goals.repeat_interleave(batch, 0),
            regions,
            torch.zeros(len(episodes), batch, dtype=torch.bool),
        )

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order)."""
        observations, episodes = episode_observations(self.robot, observations, episodes, len(self.noise))
        timer = StageTimer()
        with timer("initialise"):
            step = self._control_step(observations, episodes)
            x, levels = self.warm_start.initial(episodes, self.noise.draw(episodes, self.shape))
            x = step.fix_first_state(x)
        before_safety = x
        for level in reversed(range(levels)):
            step.before_update = x
            with timer("denoise"):
                mean, log_variance = self.denoiser(x, torch.full((x.shape[0],), level))
            if self.guidance.active(level):
                with timer("guide"):
                    mean = self.guidance(mean, log_variance, level, step)
            with timer("sample"):
                noise = self.noise.draw(episodes, self.shape) if level else None
                x = before_safety = step.fix_first_state(self.schedule.sample(mean, log_variance, noise))
            for stage in self.safety:
                if stage.active(level):
                    with timer(stage.name):
                        x = stage(x, step)
        with timer("select"):
            with torch.no_grad():
                values = self.value(
                    x[..., : self.state_dim], step.goals, torch.zeros(x.shape[0], dtype=torch.long)
                ).reshape(step.count, -1)
            moved = (
                self._moved(before_safety, x).reshape(step.count, -1) if self.config.selection == "unmoved" else None
            )
            chosen = select(values, step.unsafe, step.safe_steps, moved)
        with timer("decode"):
            actions = self.first_action(x, chosen, step.first_actions)
        plans = x.reshape(step.count, *self.shape)
        self.warm_start.remember(
            episodes, plans if step.warm_start_from is None else step.warm_start_from.reshape(plans.shape)
        )
        self.last = self._record(plans, before_safety.reshape(plans.shape), values, chosen, step, timer.seconds)
        return actions

    def _moved(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """How far (m) the last level's safety stages moved each plan's positions, at most over its steps."""
        positions = [
            self.normaliser.unnormalise(p[..., : self.state_dim].double(), "state")[..., self.position]
            for p in (before, after)
        ]
        return (positions[1] - positions[0]).norm(dim=-1).amax(dim=-1)

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget the warm-start plans (a new episode)."""
        self.warm_start.forget(episodes)

    # --- the record of a control step --------------------------------------------------------

    def _record(self, plans, before, values, chosen, step: ControlStep, timings: dict[str, float]) -> PlanRecord:
        physical = self._physical(plans)
        radius, inflation = self.robot.radius, self.robot.radius + self.config.margin

        def clearance(p):
            return plan_clearance(
                torch.as_tensor(p[..., self.position], dtype=torch.float32), step.regions, radius, inflation
            )

        unsafe = step.unsafe.numpy()
        return PlanRecord(
            physical,
            values.numpy(),
            chosen.numpy(),
            unsafe,
            unsafe.all(axis=1),
            clearance(self._physical(before)),
            clearance(physical),
            timings,
        )

    def _physical(self, plans: torch.Tensor) -> np.ndarray:
        states = self.normaliser.unnormalise(plans[..., : self.state_dim].double(), "state")
        if self.models.trajectory == "states-actions":
            states = torch.cat(
                [states, self.action_normaliser.unnormalise(plans[..., self.state_dim :].double(), "action")], dim=-1
            )
        return states.numpy()
