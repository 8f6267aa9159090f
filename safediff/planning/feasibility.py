"""The `feasible` method's stage: plans the robot can follow, safe at and between their steps.

The paper's projection makes every planned position safe, but not the plan reachable: a
projected next position can need far more acceleration than the robot has, the action
saturates and the robot drives on into the obstacle. This stage makes the plan one the robot
can execute, by alternating projections: the positions are moved out
of the unsafe regions (the paper's projection), the actions between consecutive states are
read off the plan (the inverse dynamics, or a state-action plan's own actions) and projected
onto the action set, and the states are replaced by the rollout of those actions from the
current state through the forward model learned from the offline data. After the last pass
the plan is exactly a rollout of feasible actions (the next control step still warm-starts
from the projected denoised plans: rollouts lie off the diffusion model's distribution, and
warm-starting from them planned worse, docs/lab-notes.md); it is flagged unsafe when a rollout
position, or a point between two of them, lies inside an enlarged region or outside the arena.
Where every plan of an episode is flagged (a fast obstacle closing in, and no sampled plan
escapes it), sixteen evasive manoeuvres are rolled out as well: full and half thrust in each of
the action set's eight directions for `evade_steps` steps, then its centre; the one that stays
safe longest replaces the episode's worst plan when it outlasts them all. With `escape_samples`,
as many random action sequences (uniform over the action set, a new action every `evade_steps`
steps, drawn once from a fixed seed) are rolled out beside them, and of the escapes that stay safe
longest the one that ends nearest the goal is taken: a robot that must turn before it can move
away (the Car) has few ways out among sixteen, and an escape that also heads for the goal
does not undo the progress made. The planner reads no MuJoCo model here: only the learned models
and the obstacles it observes.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from envs import RobotSpec
from safediff.models.normaliser import Normaliser
from safediff.planning.projection import ActionSetProjection, ProjectPositions
from safediff.planning.regions import Regions, safe_steps
from safediff.planning.selection import fallback_rank
from safediff.planning.step import ControlStep, StageResult
from safediff.planning.settings import FeasibleSettings


class RescaledActions(torch.nn.Module):
    """A forward model fed actions in another model's scaling (the inverse dynamics' or the
    diffusion model's): two scalings differ by an affine map, applied before the model."""

    def __init__(
        self, dynamics: torch.nn.Module, given: Normaliser, expected: Normaliser, device: torch.device | str = "cpu"
    ):
        super().__init__()
        self.dynamics = dynamics
        eye = torch.eye(given.action_low.size, dtype=torch.float64, device=device)
        offset = expected.normalise(given.unnormalise(torch.zeros_like(eye[:1]), "action"), "action")
        self.weight = (
            expected.normalise(given.unnormalise(eye, "action"), "action") - offset
        ).float()  # row i: the image of e_i
        self.offset = offset.float()

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.dynamics(state, action @ self.weight + self.offset)


class Rollout(torch.nn.Module):
    """The states (N, H, S) a forward model predicts from `first` (N, S) under `actions` (N, H-1, A).
    Each state follows from the last, so the loop is sequential; traced, it unrolls into one graph of
    the plan's horizon (one call a rollout instead of one a step: docs/lab-notes.md, 2026-12-16, night)."""

    def __init__(self, dynamics: torch.nn.Module):
        super().__init__()
        self.dynamics = dynamics

    def forward(self, first: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        states = [first]
        for t in range(actions.shape[1]):
            states.append(self.dynamics(states[-1], actions[:, t]))
        return torch.stack(states, dim=1)


class MakeFeasible:
    name = "feasible"

    def __init__(
        self,
        robot: RobotSpec,
        settings: FeasibleSettings,
        rollout: torch.nn.Module,
        inverse: torch.nn.Module | None,
        action_set: ActionSetProjection,
        positions: ProjectPositions,
    ):
        self.robot, self.settings, self.forward_model, self.inverse, self.action_set, self.positions = (
            robot,
            settings,
            rollout,
            inverse,
            action_set,
            positions,
        )
        self.state_dim = robot.state_dim
        actions = robot.actions
        centre, half = (actions.high + actions.low) / 2, (actions.high - actions.low) / 2
        directions = [d for d in itertools.product((-1.0, 0.0, 1.0), repeat=actions.dim) if any(d)]
        rotated = np.array([centre + size * np.array(d) * half for size in (1.0, 0.5) for d in directions])
        device = positions.device  # the plans'
        physical = torch.as_tensor(rotated @ np.linalg.inv(actions.matrix).T, device=device)
        self.manoeuvres = action_set.normaliser.normalise(physical, "action").float()  # (M, A)
        self.centre = action_set.normaliser.normalise(torch.as_tensor(actions.centre, device=device), "action").float()
        self._escapes: dict[int, torch.Tensor] = {}  # by horizon: the action sequences `_evade` rolls out

    def active(self, level: int) -> bool:
        return level < self.settings.feasible_levels

    def actions(self, x: torch.Tensor) -> torch.Tensor:
        """The normalised actions between consecutive states (N, H-1, A), inside the action set."""
        if self.inverse is None:
            return self.action_set(x[:, :-1, self.state_dim :])
        states = x[..., : self.state_dim]
        with torch.no_grad():
            actions = self.inverse(states[:, :-1].flatten(0, 1), states[:, 1:].flatten(0, 1))
        return self.action_set(actions).reshape(x.shape[0], x.shape[1] - 1, -1)

    def rollout(self, first: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """States (N, H, S) from `first` (N, S) under `actions` (N, H-1, A) through the forward model."""
        with torch.no_grad():
            return self.forward_model(first, actions)

    def _followed(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The plan replaced by the rollout of its own feasible actions, and the first of them: what
        the robot executes."""
        actions = self.actions(x)
        followed = x.clone()
        followed[..., : self.state_dim] = self.rollout(x[:, 0, : self.state_dim], actions)
        if self.inverse is None:
            followed[:, :-1, self.state_dim :] = actions
            followed[:, -1, self.state_dim :] = self.action_set(x[:, -1, self.state_dim :])
        return followed, actions[:, 0]

    def __call__(self, x: torch.Tensor, before: torch.Tensor, step: ControlStep) -> StageResult:
        projected = x
        for _ in range(self.settings.feasible_passes - 1):
            x = self.positions(self._followed(x)[0], before, step).plans
        x, first_actions = self._followed(x)
        lasting = self._safe_steps(x, step.regions, step.count)
        contact = self._contact_steps(x, step.regions, step.count)
        x, first_actions, lasting, contact = self._evade(x, first_actions, lasting, contact, step)
        unsafe = lasting < x.shape[1] - 1
        return StageResult(x, unsafe, lasting, first_actions, warm_start_from=projected, contact_steps=contact)

    def _evade(
        self,
        x: torch.Tensor,
        first_actions: torch.Tensor,
        lasting: torch.Tensor,
        contact: torch.Tensor | None,
        step: ControlStep,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Where every plan is flagged, the evasive manoeuvre that stays safe longest (with
        `contact_fallback`: out of contact, then safe) replaces the worst plan if it outlasts every
        plan: the plans, their first actions and how long each stays safe and out of contact."""
        horizon = x.shape[1]
        flagged = torch.nonzero((lasting < horizon - 1).all(dim=1)).flatten()  # the episodes to evade in
        if step.regions is None or not len(flagged):
            return x, first_actions, lasting, contact
        escapes = self.escapes(horizon)
        count, manoeuvres = len(flagged), len(escapes)
        actions = escapes.repeat(count, 1, 1)  # (F*M, H-1, A)
        first = step.states.reshape(step.count, step.batch, -1)[flagged, 0].repeat_interleave(manoeuvres, 0)
        candidates = x.new_zeros(count * manoeuvres, horizon, x.shape[2])
        candidates[..., : self.state_dim] = self.rollout(first, actions)
        if self.inverse is None:
            candidates[:, :-1, self.state_dim :], candidates[:, -1, self.state_dim :] = actions, self.centre
        regions = step.regions.of(flagged)
        evading = self._safe_steps(candidates, regions, count)  # (F, M)
        touching = self._contact_steps(candidates, regions, count)
        escape_rank, plan_rank = evading, lasting
        if contact is not None:
            escape_rank, plan_rank = fallback_rank(evading, touching, horizon), fallback_rank(lasting, contact, horizon)
        longest = escape_rank.max(dim=1).values
        replace = longest > plan_rank[flagged].max(dim=1).values
        if self.settings.escape_samples and step.targets is not None:
            ends = self.positions.metres(candidates)[:, -1].reshape(count, manoeuvres, 2)
            distance = (ends - step.targets[flagged, None]).norm(dim=-1)
            distance = distance.masked_fill(escape_rank < longest[:, None], float("inf"))
            best = distance[replace].argmin(dim=1)
        else:
            best = escape_rank[replace].argmax(dim=1)
        episodes = flagged[replace]
        rows = episodes * step.batch + plan_rank[episodes].argmin(dim=1)
        chosen = torch.nonzero(replace).flatten() * manoeuvres + best
        x, first_actions, lasting = x.clone(), first_actions.clone(), lasting.clone()
        x[rows] = candidates[chosen]
        first_actions[rows] = actions[chosen, 0]
        lasting.view(-1)[rows] = evading.view(-1)[chosen]
        if contact is not None:
            contact = contact.clone()
            contact.view(-1)[rows] = touching.view(-1)[chosen]
        return x, first_actions, lasting, contact

    def escapes(self, horizon: int) -> torch.Tensor:
        """The normalised action sequences (M, H-1, A) of the fallback: the sixteen manoeuvres, then the
        `escape_samples` random ones, the same at every call."""
        if horizon not in self._escapes:
            device, steps, hold = self.centre.device, horizon - 1, max(1, self.settings.evade_steps)
            held = torch.arange(steps, device=device)[:, None] < self.settings.evade_steps
            fixed = torch.where(held, self.manoeuvres[:, None], self.centre)
            pieces = -(-steps // hold)
            drawn = self.robot.actions.sample(np.random.RandomState(0), (self.settings.escape_samples, pieces))
            random = self.action_set.normaliser.normalise(torch.as_tensor(drawn, device=device), "action").float()
            self._escapes[horizon] = torch.cat([fixed, random.repeat_interleave(hold, dim=1)[:, :steps]])
        return self._escapes[horizon]

    def _contact_steps(self, x: torch.Tensor, regions: Regions | None, episodes: int) -> torch.Tensor | None:
        """(E, N) with `contact_fallback`: how long each plan stays out of contact with the bare obstacles
        (enlarged by the robot's radius alone) and inside the arena; None without it."""
        if not self.settings.contact_fallback:
            return None
        return self._safe_steps(x, None if regions is None else regions.enlarged(self.robot.radius), episodes)

    def _safe_steps(self, x: torch.Tensor, regions: Regions | None, episodes: int) -> torch.Tensor:
        """(E, N): how long each of the E episodes' N plans stays safe."""
        return safe_steps(self.positions.metres(x).reshape(episodes, -1, x.shape[1], 2), regions, self.robot.arena)
