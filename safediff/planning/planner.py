"""Safe receding-horizon planning with a trajectory diffusion model (paper Algorithm 2), batched.

At every control step, for every episode at once, B plans are denoised. `Planner.act` reads
as the algorithm: start from noise (or warm-start from the last plans), then at every noise
level denoise (the U-Net and the noise schedule), guide (the value gradient), sample, fix the
first state to the current one, and run the method's safety stages, each of which returns
what it found (`StageResult`); finally select a plan and decode its first action. Each stage
is a small object of its own module and is timed by name (`PlanRecord.timings`). Which safety
stages run is the method's (`safediff.planning.methods`).

The planner reads the benchmark only through observations and the robot's spec: the
obstacles' future comes from their current positions, velocities and sizes, with the
benchmark's constant-velocity-and-bounce motion (`envs.ObstacleSchedule`).
"""

from __future__ import annotations

import numpy as np
import torch

from safediff.models.checkpoint import Models, channels, checkpoint_name
from safediff.models.schedule import NoiseSchedule
from safediff.planning.base import PlanRecord, clearance, episode_observations, prepare, unsafe_regions
from safediff.planning.config import PlannerConfig
from safediff.planning.denoising import Denoiser, EpisodeNoise, WarmStart
from safediff.planning.distillation import AtLevel, teacher_fingerprint, teacher_settings
from safediff.planning.feasibility import RescaledActions, Rollout
from safediff.planning.fields import Waypoints
from safediff.planning.guidance import CostToGoValue, ValueGuidance
from safediff.planning.methods import diffusion_method, with_method_defaults
from safediff.planning.projection import ActionSetProjection, ProjectPositions
from safediff.planning.ranking import CostToGoRanking, ValueRanking
from safediff.planning.samplers import sampler_for
from safediff.planning.selection import FirstAction, select
from safediff.planning.step import ControlStep, StageParts, StageResult
from safediff.planning.timing import StageTimer


class Planner:
    """Plans for E episodes at once; `act(observations, episodes)` gives one action each (a `BatchPlanner`).

    `observations`: the task's observation dictionaries or flat Gymnasium observations, one per
    episode (`episode_observations`)."""

    def __init__(self, models: Models, config: PlannerConfig = PlannerConfig(), seeds: list[int] = (0,)):
        method = diffusion_method(config.method, models)
        self.schedule = NoiseSchedule(models.diffusion.diffusion)
        config = with_method_defaults(config, models)
        config.check(self.schedule.steps)
        self.models, self.config, self.robot = models, config, models.robot
        self.state_dim, self.channels = self.robot.state_dim, channels(self.robot, models.trajectory)
        self.shape = (config.batch, models.horizon, self.channels)
        self.device = device = models.device  # every tensor of a control step lives there; its results come back
        plans, steps_of_plans = (
            torch.zeros(self.shape, device=device),
            torch.zeros(config.batch, dtype=torch.long, device=device),
        )
        states, goals = plans[..., : self.state_dim], torch.zeros(config.batch, 2, device=device)
        self.unet = prepare(models.diffusion.network(device), (plans, steps_of_plans), config.trace, freeze=True)
        self.value = prepare(
            models.value.network(device), (states, goals, steps_of_plans), config.trace, freeze=False
        )  # guidance differentiates it
        inverse = models.inverse_dynamics and prepare(
            models.inverse_dynamics.network(device), (states[:, 0], states[:, 0]), config.trace, freeze=True
        )
        self.normaliser = models.diffusion.normaliser
        # Actions come from the diffusion model (states-actions) or the inverse dynamics, each in
        # its own checkpoint's scaling.
        self.action_normaliser = action_normaliser = (models.inverse_dynamics or models.diffusion).normaliser
        self.goal_scale = models.value.extra["goal_scale"]

        self.noise = EpisodeNoise(seeds, device)
        denoising, steps = config.denoising, self.schedule.steps
        distilled = denoising.sampler == "distilled"
        level = self._distilled_level(models, config) if distilled else denoising.ddim_level
        self.sampler = sampler_for(denoising.sampler, self.schedule, denoising.ddim_eta, level)
        if denoising.sampler == "ddpm":
            self.warm_start = WarmStart(
                self.schedule, config.warm_start - 1, config.warm_start, steps, len(seeds), config.warm_from_chosen
            )
            unguided_last = config.unguided_last
        else:  # the distilled model's warm start: one pass of it from the level it learned
            passes = 1 if distilled else denoising.ddim_steps
            self.warm_start = WarmStart(
                self.schedule, level, passes, denoising.ddim_cold_steps, len(seeds), config.warm_from_chosen
            )
            unguided_last = denoising.ddim_unguided_last
        self.guide_input = denoising.sampler != "ddpm" and denoising.ddim_guide == "input"
        student = (
            prepare(AtLevel(models.distilled.network(device), level), (plans, goals), config.trace, freeze=True)
            if distilled
            else None
        )
        self.denoiser = Denoiser(self.unet, self.sampler, student)
        if config.guide_by == "cost-to-go" and distilled:
            raise ValueError(
                "guide_by 'cost-to-go' guides the denoising passes, and the distilled sampler takes no guidance: "
                "pass --sampler ddpm or --sampler ddim with it"
            )
        # The cost-to-go fields, built once per episode and goal, for the ranking and the guidance that read
        # them, and the waypoints' (a field of their own, which goes round walls whatever the way's length).
        inflation = self.robot.radius + config.margin_for(self.robot)
        self.cost_to_go = (
            CostToGoRanking(self.robot, self.normaliser, inflation, len(seeds), config.goal_obstacles)
            if "cost-to-go" in (config.ranking, config.guide_by)
            else None
        )
        self.waypoints = (
            Waypoints(self.robot, inflation, len(seeds), config.goal_obstacles) if config.aim == "waypoint" else None
        )
        climbed = CostToGoValue(self.robot, self.normaliser) if config.guide_by == "cost-to-go" else None
        self.guidance = ValueGuidance(self.value, self.state_dim, config, self.schedule, unguided_last, climbed)
        action_set = ActionSetProjection(self.robot, action_normaliser)
        projection = ProjectPositions(
            self.robot,
            self.normaliser,
            action_set if models.trajectory == "states-actions" else None,
            config.iterations,
            config.consistent_velocities,
            device,
        )
        rollout = self._rollout(models) if "dynamics" in method.needs else None
        self.safety = method.stages(
            StageParts(self.robot, config, self.normaliser, action_normaliser, inverse, action_set, projection, rollout)
        )
        self.first_action = FirstAction(self.robot, inverse, action_normaliser)
        self.ranking = self.cost_to_go if config.ranking == "cost-to-go" else ValueRanking(self.value, self.state_dim)
        self.position = list(self.robot.position_indices)
        self.last: PlanRecord | None = None

    @staticmethod
    def _distilled_level(models: Models, config: PlannerConfig) -> int:
        """The noise level the distilled model learned to plan from, once it is checked to be of these
        models and of this configuration's sampler."""
        student = models.distilled
        if student is None:
            raise ValueError(
                f"sampler distilled needs {checkpoint_name('distilled', models.trajectory)}.pt beside the diffusion "
                f"model in {models.diffusion_path.parent}: train one with `safediff train distilled --robot "
                f"{models.robot.name}`"
            )
        if student.extra["teacher"] != teacher_fingerprint(models):
            raise ValueError(
                "the distilled model was distilled from another diffusion or value model than these: distil it "
                "again from them"
            )
        settings, learned = teacher_settings(config), student.extra["sampler"]
        differ = {name: (learned[name], asked) for name, asked in settings.items() if learned.get(name) != asked}
        if differ:
            raise ValueError(
                "the distilled model learned another sampler than this configuration's: "
                + ", ".join(f"{name} {was} (asked: {asked})" for name, (was, asked) in differ.items())
            )
        return learned["ddim_level"]

    def _rollout(self, models: Models) -> torch.nn.Module:
        """The forward dynamics model's rollouts of normalised plans (their states' scaling, and their
        actions'), over the plans' horizon."""
        scaling = models.dynamics.normaliser
        if not scaling.matches(self.normaliser, ("state",)):
            raise ValueError(
                "the forward dynamics model was trained with another normalisation of the states than the diffusion "
                "model"
            )
        dynamics = models.dynamics.network(self.device)
        if not scaling.matches(self.action_normaliser, ("action",)):
            dynamics = RescaledActions(dynamics, self.action_normaliser, scaling, self.device)
        rows, robot = self.config.batch, self.robot
        example = (
            torch.zeros(rows, robot.state_dim, device=self.device),
            torch.zeros(rows, models.horizon - 1, robot.action_dim, device=self.device),
        )
        return prepare(Rollout(dynamics), example, self.config.trace, freeze=True)

    def _control_step(self, observations: list, episodes: list[int]) -> ControlStep:
        batch = self.config.batch
        states = torch.as_tensor(
            self.normaliser.normalise(np.stack([o["state"] for o in observations]), "state"),
            dtype=torch.float32,
            device=self.device,
        )
        # what the models aim at, and the escapes end nearest to: the goals, or the waypoints on the way to them
        targets = (
            np.stack([o["goal"] for o in observations])
            if self.waypoints is None
            else self.waypoints(episodes, observations)
        )
        goals = torch.as_tensor(targets * self.goal_scale, dtype=torch.float32, device=self.device)
        fields = None
        if self.config.guide_by == "cost-to-go":
            grids = np.stack([self.cost_to_go.field(e, o).values for e, o in zip(episodes, observations)])
            fields = torch.as_tensor(grids, dtype=torch.float32, device=self.device)
        return ControlStep(
            episodes,
            batch,
            states.repeat_interleave(batch, 0),
            goals.repeat_interleave(batch, 0),
            unsafe_regions(
                self.robot, observations, self.models.horizon, self.config.margin_for(self.robot), self.device
            ),
            torch.as_tensor(targets, dtype=torch.float32, device=self.device),
            fields,
        )

    @torch.inference_mode()  # no autograd bookkeeping but in the guidance, which turns it back on
    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        """Actions (E, action_dim) for the observations of `episodes` (default: all, in order)."""
        observations, episodes = episode_observations(self.robot, observations, episodes, len(self.noise))
        timer = StageTimer(self.device)
        with timer("initialise"):
            step = self._control_step(observations, episodes)
            x, level, passes = self.warm_start.initial(episodes, self.noise.draw(episodes, self.shape))
            x = step.fix_first_state(x)
            jumps = self.sampler.jumps(level, passes)
        # `remaining`: the passes after this one, which stages and guidance count from the end (DDPM: the level).
        for remaining, jump in zip(reversed(range(passes)), jumps):
            guided = self.guidance.active(remaining) and not jump.distilled
            if guided and self.guide_input:
                with timer("guide"):
                    x = self.guidance(x, jump, step, noisy=True)
            with timer("denoise"):
                mean, log_variance = self.denoiser(x, jump, step.goals)
            if guided and not self.guide_input:
                with timer("guide"):
                    mean = self.guidance(mean, jump, step)
            with timer("sample"):
                noise = self.noise.draw(episodes, self.shape) if jump.to >= 0 else None
                sampled = step.fix_first_state(self.schedule.sample(mean, log_variance, noise))
            # Each stage judges the plans the one before it returned; what the last pass's stages found is the step's.
            found = StageResult(sampled)
            for stage in self.safety:
                if stage.active(remaining):
                    with timer(stage.name):
                        found = found.then(stage(found.plans, x, step))
            x = found.plans
        if found.unsafe is None:
            unsafe = torch.zeros(step.count, step.batch, dtype=torch.bool, device=self.device)
        else:
            unsafe = found.unsafe
        with timer("select"):
            values = self.ranking(x, step, observations)
            moved = self._moved(sampled, x).reshape(step.count, -1) if self.config.selection == "unmoved" else None
            chosen = select(values, unsafe, found.safe_steps, moved, contact_steps=found.contact_steps)
        with timer("decode"):
            actions = self.first_action(x, chosen, found.first_actions)
        plans = x.reshape(step.count, *self.shape)
        self.warm_start.remember(
            episodes, plans if found.warm_start_from is None else found.warm_start_from.reshape(plans.shape), chosen
        )
        self.last = self._record(plans, sampled.reshape(plans.shape), values, chosen, unsafe, step, timer.seconds)
        return actions

    def _moved(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """How far (m) the last level's safety stages moved each plan's positions, at most over its steps."""
        positions = [
            self.normaliser.unnormalise(p[..., : self.state_dim].double(), "state")[..., self.position]
            for p in (before, after)
        ]
        return (positions[1] - positions[0]).norm(dim=-1).amax(dim=-1)

    def reset(self, episodes: list[int] | None = None) -> None:
        """Forget the warm-start plans and what the ranking kept (a new episode)."""
        self.warm_start.forget(episodes)
        self.ranking.forget(episodes)
        if self.cost_to_go not in (None, self.ranking):  # the guidance's fields, where the ranking keeps none
            self.cost_to_go.forget(episodes)
        if self.waypoints is not None:
            self.waypoints.forget(episodes)

    # --- the record of a control step --------------------------------------------------------

    def _record(
        self, plans, before, values, chosen, unsafe: torch.Tensor, step: ControlStep, timings: dict[str, float]
    ) -> PlanRecord:
        physical = self._physical(plans)

        def plan_clearance(p):
            positions = torch.as_tensor(p[..., self.position], dtype=torch.float32, device=self.device)
            return clearance(self.robot, positions, step.regions)

        flags = unsafe.cpu().numpy()
        return PlanRecord(
            physical,
            values.cpu().numpy(),
            chosen.cpu().numpy(),
            flags,
            flags.all(axis=1),
            plan_clearance(self._physical(before)),
            plan_clearance(physical),
            timings,
        )

    def _physical(self, plans: torch.Tensor) -> np.ndarray:
        states = self.normaliser.unnormalise(plans[..., : self.state_dim].double(), "state")
        if self.models.trajectory == "states-actions":
            states = torch.cat(
                [states, self.action_normaliser.unnormalise(plans[..., self.state_dim :].double(), "action")], dim=-1
            )
        return states.cpu().numpy()
