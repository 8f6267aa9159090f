"""What every planner shares: the protocol evaluation drives, the observations it takes, the
regions it keeps out of, the record of what it planned, and its networks made ready to run.

The diffusion planner (`safediff.planning.planner`) and the sampling MPC
(`safediff.planning.mppi`) both stand on this floor; a method registered from outside the
package (`safediff.planning.register_method`) can too.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Mapping, Protocol, Sequence

import numpy as np
import torch

import envs
from safediff.models.checkpoint import Models
from safediff.planning.regions import Regions, plan_clearance, regions_over_plan


@dataclass
class PlanRecord:
    """What the last control step planned, per active episode, in physical units."""

    plans: np.ndarray  # (E, B, H, channels): states, then actions for the states-actions kind
    values: np.ndarray  # (E, B) each plan's score by the ranking: by default the value model's prediction
    chosen: np.ndarray  # (E,) index of the executed plan
    unsafe: np.ndarray  # (E, B) plans that the safety stages could not make safe
    fallback: np.ndarray  # (E,) no plan was safe: the executed one came from the fallback (selection.select)
    clearance_before: (
        np.ndarray
    )  # (E, B) min distance of planned positions to obstacles before the last safety stages, m
    clearance_after: np.ndarray  # (E, B) the same after them
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage of the control step


class BatchPlanner(Protocol):
    """Plans for E episodes at once: what `safediff.evaluation.episodes` drives and `Policy` wraps.

    A privileged planner (the `oracle`, which plans through each episode's own physics) also has
    `bind(environments)`: it is given the episodes' dm_control environments, in the order of its
    seeds, before it first acts (`bind_environments`, which the evaluation and the videos call),
    and refuses to act without them. The others have no `bind` and see only the observations."""

    last: PlanRecord | None  # what the last `act` planned

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order),
        as `episode_observations` reads them."""

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget what the episodes planned before (a new episode)."""


def bind_environments(planner: BatchPlanner, environments: list) -> None:
    """Give `planner` the episodes' environments if it is one that plans through them (has `bind`)."""
    bind = getattr(planner, "bind", None)
    if bind is not None:
        bind(environments)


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


def unsafe_regions(
    robot: envs.RobotSpec, observations: list, horizon: int, margin: float, device: torch.device | str = "cpu"
) -> Regions | None:
    """The obstacles at plan steps 0..H-1 of every episode, enlarged by the robot's radius and the
    safety `margin`, on `device`; None without obstacles. The regions remember their enlargement, so
    what is measured against them later (`clearance`) needs no second sum."""
    return regions_over_plan(observations, robot.arena, robot.control_timestep, horizon, robot.radius + margin, device)


def clearance(robot: envs.RobotSpec, positions: torch.Tensor, regions: Regions | None) -> np.ndarray:
    """(E, N): the smallest distance of the robot's body at plan steps 1.. of `positions` (E, N, H, 2)
    to a bare obstacle; inf without obstacles."""
    return plan_clearance(positions, regions, robot.radius)


def prepare(network: torch.nn.Module, example: tuple, trace: bool, freeze: bool) -> torch.nn.Module:
    """Evaluation mode, no parameter gradients, and traced TorchScript when `trace`. The trace is not
    traced again to be checked at every planner's start (torch's `check_trace`, which took as long as the
    trace): tests/test_planner.py checks once that the traced networks compute what the networks do."""
    network = network.eval().requires_grad_(False)
    if not trace:
        return network
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is deprecated for torch.compile, which was measured slower here (docs/speed.md).
        warnings.filterwarnings("ignore", ".*torch.jit.*deprecated", DeprecationWarning)
        warnings.filterwarnings(
            "ignore", category=torch.jit.TracerWarning
        )  # GroupNorm's batch-size check, constant here
        traced = torch.jit.trace(network, example, check_trace=False)
        traced = torch.jit.freeze(traced) if freeze else traced
        # One run outside inference mode, as the check did: TorchScript specialises a graph at its first
        # runs, and one first run in inference mode (as `act` runs) cannot be differentiated (guidance).
        traced(*example)
        return traced


def forward_model(models: Models, rows: int, trace: bool) -> torch.nn.Module:
    """The forward dynamics network, ready to run on normalised (states, actions) of `rows` rows
    (the example it is traced with), on the models' device; `safediff.planning.methods` has checked
    that it is loaded."""
    robot, device = models.robot, models.device
    example = (torch.zeros(rows, robot.state_dim, device=device), torch.zeros(rows, robot.action_dim, device=device))
    return prepare(models.dynamics.network(device), example, trace, freeze=True)
