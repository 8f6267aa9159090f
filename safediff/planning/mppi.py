"""Sampling-based MPC (MPPI) for many episodes at once: the `mppi` and `oracle` methods.

Both plan with no diffusion model: at every control step each episode samples action sequences
around its current mean sequence (the last step's, shifted by one), rolls them out, and moves
the mean to their average weighted by exp(-cost / lambda). The cost of a rollout is a distance
to the goal summed over its steps, plus a penalty for every step it would spend unsafe after
its first violation (inside an enlarged obstacle, or outside the arena), so a path that stays
safe longer always costs less. By default the executed plan is the rollout of the updated mean; where that
is unsafe and a sample is safe, the cheapest safe sample (a safe plan is never passed over for
an unsafe mean). No plan safe at all is the fallback, reported like the diffusion planner's.

`SampledMPC` is that loop; the methods differ in their rollouts, what their cost reads, and which
plan runs:
- `mppi` (`LearnedMPC`): the forward model learned from the offline data (`safediff train
  dynamics`), the model-based answer to the offline problem, over the diffusion planner's
  horizon; the straight-line distance to the goal; safety at the plan's steps and between them
  (`regions.safe_steps`), from the obstacles the robot observes; the mean's plan, as above;
- `oracle` (`OracleMPC`): each episode's own MuJoCo model (`envs.rollout.Rollouts`) from its
  full physics state, the true dynamics of any robot, contacts with the floor included; the
  shortest-path length to the goal around the static obstacles (`cost_to_go.DistanceField`), so
  it does not stall behind one; safety at every physics substep from the true obstacle schedule,
  each step after one that would end the episode (the robot's body touching an obstacle, no
  margin, or leaving the arena) costing more than any number of steps inside the margin; and the
  cheapest rollout runs, the mean's or a sample's (a rollout is what the episode will do, and a
  mean of samples that pass an obstacle on either side may do neither). It is privileged, a
  ceiling no planner of the offline setting may use: it needs the episodes' environments (`bind`,
  which `run_episodes` calls), and refuses to act without them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch

from envs import NavigationPhysics, NavigationTask, ObstacleSchedule, RobotSpec
from envs.rollout import Paths, Rollouts
from safediff.models.checkpoint import Models
from safediff.planning.base import PlanRecord, clearance, episode_observations, forward_model, unsafe_regions
from safediff.planning.cost_to_go import DistanceField
from safediff.planning.denoising import EpisodeNoise
from safediff.planning.regions import Regions, safe_steps
from safediff.planning.timing import StageTimer

if TYPE_CHECKING:
    from safediff.planning.config import PlannerConfig

Dynamics = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # physical states (N, S), actions (N, A) -> next states
UNSAFE_STEP_COST = 100.0  # m of goal distance one unsafe step costs: more than any path's distance to the goal
# unsafe steps that a step after one that ends the episode costs (the oracle's): more than any path's unsafe steps
ENDING = 1000
FIRST_STEP_ITERATIONS = (
    4  # times more MPPI updates at an episode's first step, which starts from the action set's centre
)


class SampledMPC:
    """Plans for E episodes at once; `act(observations, episodes)` gives one action each, like
    `Planner` (both are a `BatchPlanner`). A subclass gives the rollouts and their cost."""

    def __init__(
        self,
        robot: RobotSpec,
        config: PlannerConfig,
        horizon: int,
        samples: int,
        seeds: list[int],
        device: torch.device = torch.device("cpu"),
    ):
        """`device`: where the sequences are sampled and weighed (the oracle's rollouts are MuJoCo's, on the CPU)."""
        self.robot, self.config, self.horizon, self.samples, self.device = robot, config, horizon, samples, device
        actions = robot.actions
        as_tensor = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)  # noqa: E731
        # Sampled in the action set's own coordinates, where the set is a box and projecting is a clip.
        self.inverse = as_tensor(np.linalg.inv(actions.matrix))
        self.low, self.high = as_tensor(actions.low), as_tensor(actions.high)
        self.spread = config.mpc.exploration * (self.high - self.low) / 2
        self.position = list(robot.position_indices)
        self.noise = EpisodeNoise(seeds, device)
        self.means: list[torch.Tensor | None] = [None] * len(seeds)
        self.last: PlanRecord | None = None

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order): the
        task's dictionaries or flat Gymnasium observations, as `Planner.act` takes them."""
        observations, episodes = episode_observations(self.robot, observations, episodes, len(self.means))
        timer, count, steps = StageTimer(self.device), len(episodes), self.horizon - 1
        with timer("initialise"):
            start = self._start(observations, episodes)
            regions = unsafe_regions(
                self.robot, observations, self.horizon, self.config.margin_for(self.robot), self.device
            )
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
                paths = self._rollout(start, sequences)
            with timer("cost"):
                cost, lasting = self._cost(start, paths, regions)
            with timer("update"):
                mean = self._update(sequences, cost)
        with timer("select"):
            # Only the updated mean is new: the samples' paths, costs and safe steps are the last
            # iteration's (a path's cost reads that path alone), so no sample is rolled out twice.
            updated = self._rollout(start, mean[:, None])
            mean_cost, mean_lasting = self._cost(start, updated, regions)
            cost, lasting = torch.cat([mean_cost, cost], dim=1), torch.cat([mean_lasting, lasting], dim=1)
            chosen = self._choose(cost, lasting, steps)
            rows = torch.arange(count, device=self.device)
            plan = torch.cat([self._positions(updated), self._positions(paths)], dim=1)[rows, chosen]
            sequence = torch.cat([mean[:, None], sequences], dim=1)[rows, chosen]
            unsafe = lasting[rows, chosen] < steps
        for i, e in enumerate(episodes):
            self.means[e] = sequence[i]
        actions = self.robot.actions.project(self._actions(sequence[:, 0]))
        self.last = self._record(plan, -cost[rows, chosen], unsafe, regions, timer.seconds)
        return actions

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget the mean sequences (a new episode)."""
        for e in range(len(self.means)) if episodes is None else episodes:
            self.means[e] = None

    def _choose(self, cost: torch.Tensor, lasting: torch.Tensor, steps: int) -> torch.Tensor:
        """(E,) which of the mean (0) and the samples runs: the mean where it is safe or nothing is, else the
        cheapest safe sample."""
        mean_safe = lasting[:, 0] == steps
        cheapest_safe = cost[:, 1:].masked_fill(lasting[:, 1:] < steps, float("inf")).argmin(dim=1) + 1
        return torch.where(mean_safe | ~(lasting[:, 1:] == steps).any(dim=1), 0, cheapest_safe)

    def _start(self, observations: list, episodes: list[int]) -> Any:
        """What the rollouts start from and the cost reads, from the observations of `episodes`."""
        raise NotImplementedError

    def _rollout(self, start: Any, sequences: torch.Tensor) -> Any:
        """The paths of `sequences` (E, K, H-1, A) in rotated coordinates, as `_cost` reads them."""
        raise NotImplementedError

    def _cost(self, start: Any, paths: Any, regions: Regions | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(E, K) cost of every path, and how many steps each stays safe: of each path alone, not of the
        others beside it (the selection joins the samples' costs of the last iteration to the mean's)."""
        raise NotImplementedError

    def _positions(self, paths: Any) -> torch.Tensor:
        """The paths' planned positions at the control steps, (E, K, H, 2)."""
        return paths

    def _actions(self, sequences: torch.Tensor) -> np.ndarray:
        """Sequences (..., A) in rotated coordinates as actions, float64: one conversion for executed and rolled out."""
        return (sequences @ self.inverse.T).double().cpu().numpy()

    def _sample(self, mean: torch.Tensor, episodes: list[int]) -> torch.Tensor:
        """K sequences per episode around `mean` (E, H-1, A), clipped to the action set; the first is the mean.
        Each noise value is held for `noise_hold` steps: a tilt or a push held that long explores
        further than white noise, which averages out over the horizon."""
        count, samples, (steps, dim) = mean.shape[0], self.samples, mean.shape[1:]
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
        states[..., self.position] = plan[:, None].double().cpu().numpy()
        after = clearance(self.robot, plan[:, None], regions)
        flags = unsafe[:, None].cpu().numpy()
        return PlanRecord(
            states,
            values[:, None].cpu().numpy(),
            np.zeros(plan.shape[0], dtype=int),
            flags,
            flags[:, 0],
            after,
            after,
            timings,
        )


class LearnedMPC(SampledMPC):
    """`mppi`: rollouts through the forward model learned from the offline data."""

    def __init__(self, models: Models, config: PlannerConfig, seeds: list[int]):
        super().__init__(models.robot, config, models.horizon, config.mpc.samples, seeds, models.device)
        network, normaliser = forward_model(models, 2, config.trace), models.dynamics.normaliser

        def step(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            with torch.no_grad():
                following = network(normaliser.normalise(states, "state"), normaliser.normalise(actions, "action"))
            return normaliser.unnormalise(following, "state")

        self.dynamics: Dynamics = step

    def _start(self, observations: list, episodes: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        states = torch.as_tensor(np.stack([o["state"] for o in observations]), dtype=torch.float32, device=self.device)
        goals = torch.as_tensor(np.stack([o["goal"] for o in observations]), dtype=torch.float32, device=self.device)
        return states, goals

    def _rollout(self, start: tuple[torch.Tensor, torch.Tensor], sequences: torch.Tensor) -> torch.Tensor:
        """Planned positions (E, K, H, 2) from each episode's state under its sequences."""
        states = start[0]
        count, samples = sequences.shape[:2]
        current = states.repeat_interleave(samples, 0)
        actions = sequences.flatten(0, 1) @ self.inverse.T
        positions = [current[:, self.position]]
        for t in range(actions.shape[1]):  # sequential by nature: each state follows from the last
            current = self.dynamics(current, actions[:, t])
            positions.append(current[:, self.position])
        return torch.stack(positions, dim=1).reshape(count, samples, -1, 2)

    def _cost(
        self, start: tuple[torch.Tensor, torch.Tensor], paths: torch.Tensor, regions: Regions | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        goals = start[1]
        lasting = safe_steps(paths, regions, self.robot.arena)
        distance = (paths[:, :, 1:] - goals[:, None, None]).norm(dim=-1).sum(dim=-1)
        return distance + UNSAFE_STEP_COST * (paths.shape[2] - 1 - lasting), lasting


@dataclass
class _Episode:
    """What the oracle knows of one episode, built at its first step (the obstacles' sizes and the goal are its own)."""

    schedule: ObstacleSchedule
    goal: np.ndarray
    rollouts: Rollouts
    field: DistanceField


class OracleMPC(SampledMPC):
    """`oracle`: rollouts through each episode's own MuJoCo model, given by `bind`. The rollouts
    leave the obstacles out (`Rollouts(obstacles="ignored")`, the cheaper way:
    benchmarks/oracle_speed.py), since the cost keeps every plan away from them by the schedule.

    Under a task's `Perturbation` (envs/perturb.py) it plans on the nominal robot
    (`NavigationPhysics.nominal_model`) from the physics' true state: it sees neither the
    perturbed mass, gains and damping nor the observation noise, and does not know of a delay."""

    def __init__(self, robot: RobotSpec, config: PlannerConfig, seeds: list[int]):
        settings = config.oracle
        super().__init__(robot, config, settings.steps(robot) + 1, settings.oracle_samples, seeds)
        self.inflation = robot.radius + config.margin_for(robot)
        self.physics: list[NavigationPhysics] | None = None
        self.tasks: list[NavigationTask] = []
        self.episodes: list[_Episode | None] = [None] * len(seeds)

    def bind(self, environments: list) -> None:
        """The environments of the episodes, in the order of the seeds: the oracle plans through their physics."""
        if len(environments) != len(self.means):
            raise ValueError(f"bind takes one environment per episode: {len(environments)} for {len(self.means)} seeds")
        self.physics = [environment.physics for environment in environments]
        self.tasks = [environment.task for environment in environments]
        self.episodes = [None] * len(environments)

    def _start(self, observations: list, episodes: list[int]) -> list[tuple[_Episode, np.ndarray, np.ndarray]]:
        """Each episode's rollouts and field, its physics' snapshot and warm start."""
        if self.physics is None:
            raise ValueError(
                "method 'oracle' plans through each episode's own MuJoCo physics, and was given none: call "
                "planner.bind(environments) with the dm_control environments the observations come from before it "
                "acts (safediff evaluate and run_episodes do; a Policy or a Gymnasium loop has no such channel)"
            )
        found = []
        for observation, e in zip(observations, episodes):
            physics = self.physics[e]
            # what the task observed: the physics' state, plus the noise of a perturbed task's observations
            if not np.allclose(self.tasks[e].observed_state, observation["state"], rtol=1e-6, atol=1e-6):
                raise ValueError(
                    f"episode {e}'s bound environment is not where its observation says the robot is: bind the "
                    "environments the observations come from, in the order of the seeds"
                )
            known = self.episodes[e]
            goal = np.asarray(observation["goal"], dtype=np.float64)
            if known is None or known.schedule is not physics.schedule or not np.array_equal(known.goal, goal):
                settings = self.config.oracle
                field = DistanceField.around(
                    goal,
                    physics.schedule,
                    self.inflation,
                    self.robot.arena,
                    goal_obstacles=self.config.goal_obstacles,
                    edge_margin=self.config.margin_for(self.robot) if settings.field_edge else 0.0,
                )
                rollouts = Rollouts(physics, settings.threads)
                known = self.episodes[e] = _Episode(physics.schedule, goal, rollouts, field)
            found.append((known, physics.snapshot(), physics.data.qacc_warmstart.copy()))
        return found

    def _choose(self, cost: torch.Tensor, lasting: torch.Tensor, steps: int) -> torch.Tensor:
        """The cheapest plan, the mean's or a sample's: its cost ranks ending the episode above all."""
        return cost.argmin(dim=1)

    def _rollout(self, start: list, sequences: torch.Tensor) -> list[Paths]:
        actions = self._actions(sequences)
        return [episode.rollouts.run(snapshot, actions[i], warm) for i, (episode, snapshot, warm) in enumerate(start)]

    def _positions(self, paths: list[Paths]) -> torch.Tensor:
        return torch.as_tensor(np.stack([p.states[..., self.position] for p in paths]))

    def _cost(self, start: list, paths: list[Paths], regions: Regions | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The cost-to-go summed over the control steps, plus the unsafe-step penalty for every step
        after the first unsafe one and again for every unsafe step (a path unsafe from its first
        step, inside the margin already, costs less the sooner it leaves), and `ENDING` times it
        for every step after the first that would end the episode. And the steps safe at every substep."""
        costs, lasting = [], []
        for (episode, _, _), path in zip(start, paths):
            unsafe, ending = self._violations(episode.schedule, path)
            steps = unsafe.shape[1]
            safe, lasts = (np.where(v.any(axis=1), v.argmax(axis=1), steps) for v in (unsafe, ending))
            penalty = steps - safe + unsafe.sum(axis=1) + ENDING * (steps - lasts)
            costs.append(episode.field(path.states[:, 1:, self.position]).sum(axis=1) + UNSAFE_STEP_COST * penalty)
            lasting.append(safe)
        # float32 as the sequences it weighs; the rollouts themselves are float64
        return torch.as_tensor(np.stack(costs), dtype=torch.float32), torch.as_tensor(np.stack(lasting))

    def _violations(self, schedule: ObstacleSchedule, path: Paths) -> tuple[np.ndarray, np.ndarray]:
        """(K, H) each: the control steps with a substep unsafe (inside an obstacle enlarged by the
        robot's radius and the margin, a box by as much on every side as `Regions` enlarges it, or
        within the margin of the arena's edge) or ending outside the state set (a velocity beyond
        its bound: faster than the robot may go, a quadrotor diving faster than it can stop), and
        those with a substep that would end the episode (the robot's body touches an obstacle, or
        the robot leaves the arena)."""
        positions, times = path.positions[:, 1:], path.times[1:]
        ending = (np.abs(positions) > self.robot.arena).any(axis=-1)
        unsafe = (np.abs(positions) > self.robot.arena - self.config.margin_for(self.robot)).any(axis=-1)
        if len(schedule):
            offset = positions[:, :, None] - schedule.positions(times)  # (K, T, M, 2)
            boxes = schedule.is_box
            for inflation, found in ((self.inflation, unsafe), (self.robot.radius, ending)):
                reach = schedule.sizes + inflation
                found |= (np.abs(offset[..., boxes, :]) < reach[boxes]).all(axis=-1).any(axis=-1)
                found |= ((offset[..., ~boxes, :] ** 2).sum(axis=-1) < reach[~boxes, 0] ** 2).any(axis=-1)
        steps = path.states.shape[1] - 1
        beyond = (np.abs(path.states[:, 1:]) > self.robot.state_bounds[1]).any(axis=-1)
        unsafe = unsafe.reshape(len(unsafe), steps, -1).any(axis=-1) | beyond
        return unsafe, ending.reshape(len(ending), steps, -1).any(axis=-1)
