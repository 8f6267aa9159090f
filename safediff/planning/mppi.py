"""Sampling-based MPC (MPPI) for many episodes at once: the `mppi` and `oracle` methods.

Both plan over the diffusion planner's horizon with no diffusion model: at every control step
each episode samples `samples` action sequences around its current mean sequence (the last
step's, shifted by one), rolls them out, and moves the mean to their average weighted by
exp(-cost / lambda). The cost of a rollout is the distance to the goal summed over its steps,
plus a penalty for every step it would spend unsafe after its first violation (inside an
enlarged obstacle, at a step or between two, or outside the arena), so a path that stays safe
longer always costs less. The executed plan is the rollout of the updated mean; where that is
unsafe and a sample is safe, the cheapest safe sample (a safe plan is never passed over for an
unsafe mean). No plan safe at all is the fallback, reported like the diffusion planner's.

They differ only in the dynamics they roll out through: `mppi` the forward model learned from
the offline data (`safediff train dynamics`), the model-based answer to the offline problem;
`oracle` the robot's true equations of motion (`envs.RobotSpec.integrate`), a ceiling that no
planner of the offline setting may use.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch

from envs import RobotSpec
from safediff.models.checkpoint import Models
from safediff.planning.denoising import EpisodeNoise
from safediff.planning.base import PlanRecord, clearance, episode_observations, forward_model, unsafe_regions
from safediff.planning.regions import Regions, safe_steps
from safediff.planning.settings import as_floats, check_limits, check_numbers
from safediff.planning.timing import StageTimer

if TYPE_CHECKING:
    from safediff.planning.config import PlannerConfig

Dynamics = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # physical states (N, S), actions (N, A) -> next states
UNSAFE_STEP_COST = 100.0  # m of goal distance one unsafe step costs: more than any path's distance to the goal
# RK4 steps per control step of the oracle: against MuJoCo over 40 quadrotor steps, 1 errs by
# 0.27 mm, 2 by 0.015 mm, 5 by 0.0004 mm; the double integrator is exact at any count.
ORACLE_SUBSTEPS = 2
FIRST_STEP_ITERATIONS = (
    4  # times more MPPI updates at an episode's first step, which starts from the action set's centre
)


@dataclass(frozen=True)
class MPCSettings:
    """The `mppi` and `oracle` methods' own settings."""

    samples: int = field(default=256, metadata={"help": "action sequences sampled per episode and MPC iteration"})
    mpc_iterations: int = field(
        default=1, metadata={"help": "MPPI updates per control step (the first step of an episode: 4 times as many)"}
    )
    temperature: float = field(
        default=0.05, metadata={"help": "MPPI's lambda, relative to the spread of the costs of a step's samples"}
    )
    exploration: float = field(
        default=0.5,
        metadata={"help": "std of the sampled action noise, as a fraction of the action set's half-width"},
    )
    noise_hold: int = field(default=5, metadata={"help": "control steps each sampled noise value is held"})

    def __post_init__(self) -> None:
        as_floats(self, "temperature", "exploration")

    def check(self) -> None:
        check_limits(
            {
                "samples": (self.samples, 2, 65536),
                "mpc_iterations": (self.mpc_iterations, 1, 100),
                "noise_hold": (self.noise_hold, 1, 1000),
            }
        )
        check_numbers(
            {
                "temperature": (self.temperature, self.temperature > 0, "> 0"),
                "exploration": (self.exploration, self.exploration > 0, "> 0"),
            }
        )


def learned_dynamics(models: Models, trace: bool) -> Dynamics:
    """The forward dynamics model, in physical units."""
    network, normaliser = forward_model(models, 2, trace), models.dynamics.normaliser

    def step(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            following = network(normaliser.normalise(states, "state"), normaliser.normalise(actions, "action"))
        return normaliser.unnormalise(following, "state")

    return step


def true_dynamics(robot: RobotSpec) -> Dynamics:
    """The robot's equations of motion: privileged, for the oracle alone."""
    if robot.equations is None:
        raise ValueError(
            f"method 'oracle' needs the robot's equations of motion, and robot {robot.name!r} has none "
            "(RobotSpec.equations)"
        )
    return lambda states, actions: torch.as_tensor(
        robot.integrate(states.double().numpy(), actions.double().numpy(), ORACLE_SUBSTEPS), dtype=torch.float32
    )


class SampledMPC:
    """Plans for E episodes at once; `act(observations, episodes)` gives one action each, like
    `Planner` (both are a `BatchPlanner`)."""

    def __init__(self, robot: RobotSpec, config: PlannerConfig, horizon: int, dynamics: Dynamics, seeds: list[int]):
        self.robot, self.config, self.horizon, self.dynamics = robot, config, horizon, dynamics
        actions = robot.actions
        as_tensor = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        # Sampled in the action set's own coordinates, where the set is a box and projecting is a clip.
        self.inverse = as_tensor(np.linalg.inv(actions.matrix))
        self.low, self.high = as_tensor(actions.low), as_tensor(actions.high)
        self.spread = config.mpc.exploration * (self.high - self.low) / 2
        self.position = list(robot.position_indices)
        self.noise = EpisodeNoise(seeds)
        self.means: list[torch.Tensor | None] = [None] * len(seeds)
        self.last: PlanRecord | None = None

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order): the
        task's dictionaries or flat Gymnasium observations, as `Planner.act` takes them."""
        observations, episodes = episode_observations(self.robot, observations, episodes, len(self.means))
        timer, count, steps = StageTimer(), len(episodes), self.horizon - 1
        with timer("initialise"):
            states = torch.as_tensor(np.stack([o["state"] for o in observations]), dtype=torch.float32)
            goals = torch.as_tensor(np.stack([o["goal"] for o in observations]), dtype=torch.float32)
            regions = unsafe_regions(self.robot, observations, self.horizon, self.config.margin)
            centre = (self.low + self.high) / 2
            warm = [self.means[e] for e in episodes]
            mean = torch.stack(
                [centre.expand(steps, -1) if w is None else torch.cat([w[1:], centre[None]]) for w in warm]
            )
            # All of a call's episodes get the first step's updates if one of them starts: in an
            # evaluation they all start together, so an episode's result does not depend on the others.
            iterations = self.config.mpc.mpc_iterations * (FIRST_STEP_ITERATIONS if any(w is None for w in warm) else 1)
        for _ in range(iterations):
            with timer("sample"):
                sequences = self._sample(mean, episodes)  # (E, K, H-1, A), rotated coordinates
            with timer("rollout"):
                paths = self._rollout(states, sequences)
            with timer("cost"):
                cost, lasting = self._cost(paths, goals, regions)
            with timer("update"):
                mean = self._update(sequences, cost)
        with timer("select"):
            plan_sequence = torch.cat([mean[:, None], sequences], dim=1)
            plans = self._rollout(states, plan_sequence)
            cost, lasting = self._cost(plans, goals, regions)
            mean_safe = lasting[:, 0] == steps
            cheapest_safe = cost[:, 1:].masked_fill(lasting[:, 1:] < steps, float("inf")).argmin(dim=1) + 1
            chosen = torch.where(mean_safe | ~(lasting[:, 1:] == steps).any(dim=1), 0, cheapest_safe)
            rows = torch.arange(count)
            plan, sequence = plans[rows, chosen], plan_sequence[rows, chosen]
            unsafe = lasting[rows, chosen] < steps
        for i, e in enumerate(episodes):
            self.means[e] = sequence[i]
        actions = self.robot.actions.project((sequence[:, 0] @ self.inverse.T).double().numpy())
        self.last = self._record(plan, -cost[rows, chosen], unsafe, regions, timer.seconds)
        return actions

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget the mean sequences (a new episode)."""
        for e in range(len(self.means)) if episodes is None else episodes:
            self.means[e] = None

    def _sample(self, mean: torch.Tensor, episodes: list[int]) -> torch.Tensor:
        """K sequences per episode around `mean` (E, H-1, A), clipped to the action set; the first is the mean.
        Each noise value is held for `noise_hold` steps: a tilt or a push held that long explores
        further than white noise, which averages out over the horizon."""
        count, samples, (steps, dim) = mean.shape[0], self.config.mpc.samples, mean.shape[1:]
        hold = self.config.mpc.noise_hold
        knots = -(-steps // hold)
        noise = (
            self.noise.draw(episodes, (samples, knots, dim))
            .reshape(count, samples, knots, dim)
            .repeat_interleave(hold, dim=2)[:, :, :steps]
            * self.spread
        )
        noise[:, 0] = 0
        return torch.clamp(mean[:, None] + noise, self.low, self.high)

    def _rollout(self, states: torch.Tensor, sequences: torch.Tensor) -> torch.Tensor:
        """Planned positions (E, K, H, 2) from each episode's state under its sequences."""
        count, samples = sequences.shape[:2]
        current = states.repeat_interleave(samples, 0)
        actions = sequences.flatten(0, 1) @ self.inverse.T
        positions = [current[:, self.position]]
        for t in range(actions.shape[1]):  # sequential by nature: each state follows from the last
            current = self.dynamics(current, actions[:, t])
            positions.append(current[:, self.position])
        return torch.stack(positions, dim=1).reshape(count, samples, -1, 2)

    def _cost(
        self, paths: torch.Tensor, goals: torch.Tensor, regions: Regions | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(E, K) cost of every path, and how many steps each stays safe."""
        lasting = safe_steps(paths, regions, self.robot.arena)
        distance = (paths[:, :, 1:] - goals[:, None, None]).norm(dim=-1).sum(dim=-1)
        return distance + UNSAFE_STEP_COST * (paths.shape[2] - 1 - lasting), lasting

    def _update(self, sequences: torch.Tensor, cost: torch.Tensor) -> torch.Tensor:
        """The weighted mean of the sequences, lambda relative to each episode's median excess cost."""
        excess = cost - cost.min(dim=1, keepdim=True).values
        scale = self.config.mpc.temperature * excess.median(dim=1, keepdim=True).values.clamp(min=1e-6)
        weights = torch.softmax(-excess / scale, dim=1)
        return (weights[..., None, None] * sequences).sum(dim=1)

    def _record(
        self,
        plan: torch.Tensor,
        values: torch.Tensor,
        unsafe: torch.Tensor,
        regions: Regions | None,
        timings: dict[str, float],
    ) -> PlanRecord:
        """The executed plans in `PlanRecord`'s layout: one plan per episode, its positions (the
        states the MPC rolls out are not kept)."""
        states = np.zeros((plan.shape[0], 1, self.horizon, self.robot.state_dim))
        states[..., self.position] = plan[:, None].double().numpy()
        after = clearance(self.robot, plan[:, None], regions)
        flags = unsafe[:, None].numpy()
        return PlanRecord(
            states,
            values[:, None].numpy(),
            np.zeros(plan.shape[0], dtype=int),
            flags,
            flags[:, 0],
            after,
            after,
            timings,
        )
