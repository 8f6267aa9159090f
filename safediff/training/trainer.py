"""Training of every model kind on an offline dataset, in one loop.

Each model kind is an `Objective` (`OBJECTIVES`): the windows it learns from, the batch it draws
from them, its loss and what its checkpoint keeps besides the weights. `train` is the same loop
for all of them. Every `eval_every` steps the EMA weights are scored on fixed held-out windows;
the best are kept in `<name>.pt`, and `<name>.resume.pt` holds what `--resume` needs. Both are
written atomically, with a CSV log of the losses and, at the end, a PNG of the curves. Ctrl-C
stops the run at the end of the step it interrupts and writes the resume state of that step
first (`Interrupted`), so no step is lost and `--resume` goes on as if there had been no stop.

Under `torchrun` every process trains on its shard of the windows with its own random stream
(rank 0's is a single process's), DistributedDataParallel averages the gradients, and rank 0
alone scores, writes and reports (`safediff.training.distributed`). The checkpoint's `training` record
says how many processes trained it from which step; a run resumes with any number of them
(with the same number each process continues its own stream, with another each starts a
stream of its own from the seed, its rank and the step).
"""

from __future__ import annotations

import copy
import csv
from abc import ABC, abstractmethod
import signal
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

import envs
from safediff.config import TRAJECTORY_KINDS, Preset, TrainConfig
from safediff.data.dataset import Dataset
from safediff.training.distributed import Processes
from safediff.models.checkpoint import Checkpoint, Models, atomic_save, build_network, checkpoint_name, read
from safediff.models.normaliser import Normaliser
from safediff.models.schedule import NoiseSchedule
from safediff.paths import check_output_folder, check_replaceable
from safediff.planning.denoising import shift_plans
from safediff.planning.distillation import GuidedSampler
from safediff import figures

NEAR_GOAL_SPREAD = 1.0  # m, spread of the value model's goals drawn near a window's path
VALUE_TARGET = "-sqrt(mean_t |p_t - g|^2) / arena"  # a strictly increasing function of R_g for a fixed H
# The preset's sections every run records; an objective's own `sections` come after the training settings.
RECORDED_SECTIONS = ("unet", "value", "inverse_dynamics", "diffusion")

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class Rows:
    """The dataset's rows on the training device, as every objective reads them: states and actions
    normalised, positions in metres."""

    robot: envs.RobotSpec
    horizon: int
    schedule: NoiseSchedule
    states: torch.Tensor
    actions: torch.Tensor
    positions: torch.Tensor

    @classmethod
    def of(
        cls, robot: envs.RobotSpec, dataset: Dataset, horizon: int, schedule: NoiseSchedule, device: torch.device
    ) -> Rows:
        normaliser = Normaliser.for_robot(robot)

        def normalised(values: np.ndarray, part: str) -> torch.Tensor:
            return torch.as_tensor(
                normaliser.normalise(values.astype(np.float64), part), dtype=torch.float32, device=device
            )

        positions = torch.as_tensor(dataset.states[:, list(robot.position_indices)], dtype=torch.float32, device=device)
        return cls(
            robot,
            horizon,
            schedule,
            normalised(dataset.states, "state"),
            normalised(dataset.actions, "action"),
            positions,
        )

    def window(self, first: torch.Tensor) -> torch.Tensor:
        """The rows of the windows of `horizon` steps that start at `first`, one window a line."""
        return first[:, None] + torch.arange(self.horizon, device=first.device)

    def goals(self, random: np.random.Generator, first: torch.Tensor) -> torch.Tensor:
        """Goals (m) for the windows that start at `first`: half uniform over the arena, half near a
        point of the window's own path (the value model's, `Value`)."""
        arena, count = self.robot.arena, len(first)
        uniform = random.uniform(-arena, arena, size=(count, 2))
        offsets = torch.as_tensor(random.integers(self.horizon, size=count), device=first.device)
        on_path = self.positions[first + offsets]
        near = np.clip(on_path.cpu().numpy() + random.normal(0.0, NEAR_GOAL_SPREAD, size=uniform.shape), -arena, arena)
        goals = np.where(random.random(count)[:, None] < 0.5, near, uniform)
        return torch.as_tensor(goals, dtype=torch.float32, device=first.device)

    def noise_steps(self, size: int, generator: torch.Generator) -> torch.Tensor:
        """Diffusion steps k drawn uniformly, one per window."""
        return torch.randint(0, self.schedule.steps, (size,), generator=generator).to(self.states.device)


@dataclass(frozen=True)
class Teacher:
    """What an objective that learns from models (`Distillation`) learns from: their checkpoint folder,
    and how many times the planner's guidance scale its sampler guides with (`GuidedSampler`)."""

    folder: Path
    guidance_boost: float = 1.0

    def __post_init__(self) -> None:
        if not self.guidance_boost > 0:
            raise ValueError(
                f"the guidance boost multiplies the guidance scale: it must be > 0, not {self.guidance_boost}"
            )


class Objective(ABC):
    """What one model kind learns. `draw` makes a batch from the first rows of its windows (with
    the numpy stream for choices, the torch generator for noise), `loss` scores a network on a
    batch; `extra` is what its checkpoint keeps besides the weights. `teacher`: the models an
    objective learns from, where it learns from models (`Distillation`)."""

    sections: tuple[str, ...] = ()  # preset sections recorded besides RECORDED_SECTIONS
    of_trajectories = False  # whether the model is of a trajectory kind (TRAJECTORY_KINDS)

    def __init__(self, rows: Rows, trajectory: str | None = None, teacher: Teacher | None = None):
        self.rows, self.trajectory = rows, trajectory

    def length(self) -> int:
        """Steps per window: the planning horizon unless the model learns from single transitions."""
        return self.rows.horizon

    @abstractmethod
    def draw(self, first: torch.Tensor, random: np.random.Generator, generator: torch.Generator) -> Batch: ...

    @abstractmethod
    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor: ...

    def extra(self) -> dict:
        return {}

    def recorded(self) -> dict:
        """What its runs record besides the preset's sections, and resume only with."""
        return {}

    def start(self, network: nn.Module) -> None:
        """Set the network's first weights; the default keeps its random ones."""


class Diffusion(Objective):
    """Windows of H steps (states, or states and actions) are noised to a random step k and the
    U-Net learns to predict the noise or the clean window (config). As in Diffuser, the first
    state is given clean (the planner fixes it to the current state), so it is neither noised nor
    part of the loss."""

    of_trajectories = True

    def draw(self, first: torch.Tensor, random: np.random.Generator, generator: torch.Generator) -> Batch:
        rows, steps = self.rows.window(first), self.rows.noise_steps(len(first), generator)
        x0 = self.rows.states[rows]
        if self.trajectory == "states-actions":
            x0 = torch.cat([x0, self.rows.actions[rows]], dim=-1)
        return {"steps": steps, "x0": x0, "noise": torch.randn(x0.shape, generator=generator).to(x0.device)}

    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor:
        x0, noise, steps = batch["x0"], batch["noise"], batch["steps"]
        schedule, state_dim = self.rows.schedule, self.rows.robot.state_dim
        noisy = schedule.noise(x0, steps, noise)
        noisy[:, 0, :state_dim] = x0[:, 0, :state_dim]
        error = (network(noisy, steps) - schedule.target(x0, noise)) ** 2
        given = torch.zeros_like(error, dtype=torch.bool)
        given[:, 0, :state_dim] = True
        return error[~given].mean()


class Value(Objective):
    """V(tau^k, g) learns R_g(tau) = -sum_t |p_t - g|^2 of the clean window from its noised
    states (paper eq. 17). Each window is paired with a fresh goal at every draw: the reward
    is a known function of positions and goal, and the planner meets goals anywhere, while a
    dataset goal is only where a random walk happened to be heading. Half the goals are
    uniform over the arena; half lie near the window's own path (a point of it plus 1 m of
    Gaussian spread), because uniform goals alone are almost never close to a window, and
    close to the goal is where the planner needs the value to be precise. The network learns
    -sqrt(-R_g / H) / arena, minus the root-mean-square distance to the goal in arena units:
    a strictly increasing function of R_g (same ranking of plans, gradients in the same
    direction), in [-2.9, 0]. Squared distances span three orders of magnitude over the
    arena, and a network fitted to them by squared error is imprecise near the goal
    (docs/lab-notes.md), which is where it matters."""

    def draw(self, first: torch.Tensor, random: np.random.Generator, generator: torch.Generator) -> Batch:
        rows, steps = self.rows.window(first), self.rows.noise_steps(len(first), generator)
        arena, positions = self.rows.robot.arena, self.rows.positions
        goal = self.rows.goals(random, first)
        distance = ((positions[rows] - goal[:, None]) ** 2).sum(-1)
        states = self.rows.states[rows]
        return {
            "steps": steps,
            "states": states,
            "goal": goal / arena,  # the goal in the units of normalised positions
            "target": -distance.mean(-1).sqrt() / arena,
            "noise": torch.randn(states.shape, generator=generator).to(states.device),
        }

    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor:
        noisy = self.rows.schedule.noise(batch["states"], batch["steps"], batch["noise"])
        return ((network(noisy, batch["goal"], batch["steps"]) - batch["target"]) ** 2).mean()

    def extra(self) -> dict:
        return {"target": VALUE_TARGET, "goal_scale": 1.0 / self.rows.robot.arena}


class Transition(Objective):
    """A model of one transition (s_t, a_t, s_t+1), from consecutive rows."""

    def length(self) -> int:
        return 2

    def draw(self, first: torch.Tensor, random: np.random.Generator, generator: torch.Generator) -> Batch:
        states, actions = self.rows.states, self.rows.actions
        return {"state": states[first], "next_state": states[first + 1], "action": actions[first]}


class InverseDynamics(Transition):
    """a_t from (s_t, s_t+1)."""

    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor:
        return ((network(batch["state"], batch["next_state"]) - batch["action"]) ** 2).mean()


class Dynamics(Transition):
    """s_t+1 from (s_t, a_t), the forward model."""

    sections = ("dynamics",)  # recorded by this kind alone, so that runs of the other kinds resume as before

    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor:
        return ((network(batch["state"], batch["action"]) - batch["next_state"]) ** 2).mean()


class Distillation(Objective):
    """A goal-conditioned U-Net learns in one pass the plan the guided DDIM sampler (`GuidedSampler`,
    `feasible`'s defaults) makes from the diffusion and value models in the `teacher` folder. Its
    inputs are what the planner's warm start gives it: a window noised to the sampler's level, with
    a goal drawn as the value model's, then, for up to `WARM_STARTS` control steps, the model's own
    plan from it shifted by one step and noised again, as the next control step starts from it (its
    own plans, not the sampler's: a model that learns only from the sampler's plans drifts from them
    over an episode, docs/lab-notes.md). It predicts the noise that takes its input to the sampler's
    plan, so it starts as the U-Net's own one-pass DDIM jump (its weights,
    `GoalConditionedUNet.start_from`), and is scored on the plans, less their given first state."""

    of_trajectories = True
    WARM_STARTS = 3  # the most control steps an input is the model's own plan of

    def __init__(self, rows: Rows, trajectory: str | None = None, teacher: Teacher | None = None):
        super().__init__(rows, trajectory)
        if teacher is None:
            raise ValueError("a distilled model learns from a teacher: the folder of its diffusion and value models")
        try:
            models = Models.load(teacher.folder, rows.robot.name, trajectory).to(rows.states.device)
        except FileNotFoundError as error:
            raise FileNotFoundError(
                f"{error}: a distilled model learns from the diffusion and value models of its teacher folder "
                "(--teacher, default --out)"
            ) from None
        if models.horizon != rows.horizon:
            raise ValueError(
                f"the teacher in {teacher.folder} plans {models.horizon} steps, the preset {rows.horizon}: distil with "
                "the teacher's preset"
            )
        self.sampler = GuidedSampler(models, guidance_boost=teacher.guidance_boost)
        self.network: nn.Module | None = None  # the model trained (`start`), whose plans its inputs follow

    def draw(self, first: torch.Tensor, random: np.random.Generator, generator: torch.Generator) -> Batch:
        if self.network is None:
            raise RuntimeError("Distillation.start(network) comes first: the inputs follow the trained model's plans")
        rows = self.rows.window(first)
        x0 = self.rows.states[rows]
        if self.trajectory == "states-actions":
            x0 = torch.cat([x0, self.rows.actions[rows]], dim=-1)
        goals = self.rows.goals(random, first) * self.sampler.goal_scale
        noise = torch.randn((self.WARM_STARTS + 1, *x0.shape), generator=generator).to(x0.device)
        noisy = self._noised(x0, noise[0])
        warm_starts = torch.as_tensor(random.integers(self.WARM_STARTS + 1, size=len(first)), device=x0.device)
        with torch.no_grad():
            for start in range(self.WARM_STARTS):
                again = warm_starts > start
                plans = self._plans(self.network, noisy[again], goals[again])
                noisy[again] = self._noised(shift_plans(plans), noise[start + 1][again])
        return {"noisy": noisy, "goals": goals, "plans": self.sampler(noisy, goals)}

    def _noised(self, plans: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """The plans at the sampler's level, their first state given."""
        levels = torch.full((len(plans),), self.sampler.level, device=plans.device)
        noisy = self.rows.schedule.noise(plans, levels, noise)
        noisy[:, 0, : self.rows.robot.state_dim] = plans[:, 0, : self.rows.robot.state_dim]
        return noisy

    def _plans(self, network: nn.Module, noisy: torch.Tensor, goals: torch.Tensor, clip: bool = True) -> torch.Tensor:
        levels = torch.full((len(noisy),), self.sampler.level, device=noisy.device)
        return self.rows.schedule.predicted_x0(noisy, levels, network(noisy, goals, levels), clip=clip)

    def loss(self, network: nn.Module, batch: Batch) -> torch.Tensor:
        plans = self._plans(network, batch["noisy"], batch["goals"], clip=False)
        return ((plans - batch["plans"])[:, 1:] ** 2).mean()

    def start(self, network: nn.Module) -> None:
        network.start_from(self.sampler.unet)
        self.network = network

    def extra(self) -> dict:
        """The sampler learned and its teacher's weights, which the planner checks."""
        boost = self.sampler.guidance_boost
        return {
            "sampler": self.sampler.settings,
            "teacher": self.sampler.fingerprint,
            **({"guidance_boost": boost} if boost != 1 else {}),  # a model without it learned the sampler as it is
        }

    def recorded(self) -> dict:
        return {"distillation": {**self.extra(), "warm_starts": self.WARM_STARTS}}


OBJECTIVES: dict[str, type[Objective]] = {
    "diffusion": Diffusion,
    "value": Value,
    "inverse-dynamics": InverseDynamics,
    "dynamics": Dynamics,
    "distilled": Distillation,
}


class Batches:
    """An objective's batches: of its training windows (this process's shard), or of the held-out
    ones, which every process scores alike."""

    def __init__(self, objective: Objective, dataset: Dataset, processes: Processes = Processes()):
        self.objective, length = objective, objective.length()
        self.train_windows = dataset.windows(length, test=False)[processes.rank :: processes.world_size]
        self.test_windows = dataset.windows(length, test=True)
        if len(self.train_windows) == 0 or len(self.test_windows) == 0:
            raise ValueError(
                f"dataset has no windows of {length} steps in its train or test split; collect more or longer "
                "trajectories"
            )

    def draw(self, random: np.random.Generator, size: int, test: bool = False) -> Batch:
        windows = self.test_windows if test else self.train_windows
        first = torch.as_tensor(random.choice(windows, size=size), device=self.objective.rows.states.device)
        generator = torch.Generator().manual_seed(int(random.integers(2**62)))
        return self.objective.draw(first, random, generator)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped training after `step`, whose resume state is in `resume_path`."""

    def __init__(self, step: int, resume_path: Path):
        super().__init__(f"stopped at step {step}; train(..., resume=True) goes on from {resume_path}")
        self.step, self.resume_path = step, resume_path


class _CtrlC:
    """Notes Ctrl-C instead of raising it mid-step, where a batch is drawn but not trained on or the
    optimiser half applied; `asked` then says, at a step boundary, whether any process was
    interrupted, so all stop at the same step. Outside the main thread, or where SIGINT has a
    handler of its own or is ignored, Ctrl-C is left as it was."""

    def __init__(self) -> None:
        self.noted, self.previous = False, None

    def __enter__(self) -> _CtrlC:
        if threading.current_thread() is threading.main_thread() and (
            signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self.previous = signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum: int, frame: object) -> None:
        self.noted = True

    def __exit__(self, *exception: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def asked(self, processes: Processes) -> bool:
        return processes.mean(float(self.noted)) > 0


def _update_ema(ema: nn.Module, network: nn.Module, decay: float) -> None:
    with torch.no_grad():
        for average, current in zip(ema.parameters(), network.parameters()):
            average.lerp_(current, 1 - decay)


def _without_steps(config: dict) -> dict:
    """A run's configuration less its length: resuming with more steps extends the run."""
    return {**config, "training": {k: v for k, v in config["training"].items() if k != "steps"}}


def _resumable(path: Path, config: dict, dataset: Dataset, robot: envs.RobotSpec, steps: int) -> dict:
    """The resume state in `path`, refused if another run made it or it is past `steps`."""
    state = read(path)
    if (
        _without_steps(state["config"]) != _without_steps(config)
        or state["dataset"] != dataset.fingerprint
        or state["robot"] != robot.name
    ):
        raise ValueError(
            f"{path} was made with another configuration, robot or dataset; remove it or train without --resume"
        )
    if state["step"] > steps:
        raise ValueError(f"{path} is at step {state['step']}, past the {steps} steps asked for")
    return state


def _write_log(log: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=["step", "train_loss", "held_out_loss"])
        writer.writeheader()
        writer.writerows(log)


def _plot(log: list[dict], path: Path, title: str) -> None:
    figure, axis = figures.pyplot().subplots(figsize=(6, 4))
    steps = [row["step"] for row in log]
    axis.plot(steps, [row["train_loss"] for row in log], label="train")
    axis.plot(steps, [row["held_out_loss"] for row in log], label="held out (EMA)")
    axis.set(xlabel="step", ylabel="loss", yscale="log", title=title)
    axis.legend()
    figures.save(figure, path)


def _trajectory_of(kind: str, trajectory: str | None) -> str | None:
    """The trajectory kind a model of `kind` is of (None for kinds of none), refusing an unknown
    model kind or a missing trajectory kind."""
    if kind not in OBJECTIVES:
        raise ValueError(f"unknown model kind {kind!r}; valid kinds: {list(OBJECTIVES)}")
    if not OBJECTIVES[kind].of_trajectories:
        return None
    if trajectory not in TRAJECTORY_KINDS:
        raise ValueError(f"a {kind} model needs a trajectory kind out of {list(TRAJECTORY_KINDS)}, got {trajectory!r}")
    return trajectory


def _recorded(preset: Preset, settings: TrainConfig, objective: Objective) -> dict:
    """The configuration a run records, in its checkpoints and resume state, and resumes only with."""
    sections = {name: asdict(getattr(preset, name)) for name in RECORDED_SECTIONS}
    own = {name: asdict(getattr(preset, name)) for name in objective.sections}
    return {"preset": preset.name, **sections, "training": asdict(settings), **own, **objective.recorded()}


def _random_stream(seed: int, processes: Processes, step: int = 0) -> np.random.Generator:
    """Rank 0 of a fresh run draws what a single process draws; every other stream is its own."""
    if processes.rank == 0 and step == 0:
        return np.random.default_rng(seed)
    return np.random.default_rng((seed, processes.rank, step))


@dataclass(frozen=True)
class RunFiles:
    """What a training run writes into its folder: the best checkpoint, the resume state, the losses' CSV
    log and their plot."""

    folder: Path
    name: str  # the model's file stem (`checkpoint_name`)
    best: Path
    resume: Path
    log: Path
    plot: Path

    @classmethod
    def of(cls, folder: Path, name: str) -> RunFiles:
        return cls(folder, name, *(folder / f"{name}{suffix}" for suffix in (".pt", ".resume.pt", ".csv", ".png")))

    def check(self, resume: bool, overwrite: bool) -> None:
        """Refuse, before any work, a folder that cannot be written or another run's files there."""
        check_output_folder(self.folder, "checkpoint folder")
        if not (resume and self.resume.is_file()):
            check_replaceable(
                [self.best, self.resume, self.log, self.plot],
                f"training {self.name} into {self.folder}",
                overwrite,
                f"add --resume to continue the run in {self.resume}" if self.resume.is_file() else "",
            )


class _Run:
    """One training run's state: the network, its EMA, the optimiser, this process's random stream, the
    step, the best held-out loss, the log, and the losses summed since the last evaluation; saved whole
    as the resume state, so that `--resume` goes on exactly."""

    def __init__(self, network: nn.Module, settings: TrainConfig, processes: Processes, config: dict):
        self.network, self.settings, self.processes, self.config = network, settings, processes, config
        self.ema = copy.deepcopy(network).requires_grad_(False)
        self.optimiser = torch.optim.Adam(network.parameters(), lr=settings.learning_rate)
        self.random = _random_stream(settings.seed, processes)
        self.step, self.best, self.log, self.seconds, self.spans = 0, float("inf"), [], 0.0, []
        self.saved: int | None = None  # the step of the last resume state written
        self.running, self.count = 0.0, 0
        self.started = 0.0  # `time.perf_counter()` at the run's start, the seconds before a resume counted in

    def restore(self, state: dict) -> None:
        """Go on from a resume state: each process its own stream where their number is the same, else a
        stream of its own from the seed, its rank and the step."""
        self.network.load_state_dict(state["network"])
        self.ema.load_state_dict(state["ema"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.step, self.best, self.log, self.seconds = state["step"], state["best"], state["log"], state["seconds"]
        self.saved = self.step
        self.spans = state.get("processes", [{"from_step": 0, "world_size": 1}])
        streams = state["random_of_ranks"] if "random_of_ranks" in state else [state["random"]]
        rank = self.processes.rank
        if len(streams) == self.processes.world_size:
            self.random.bit_generator.state = streams[rank]
            self.running, self.count = state.get("loss_sums_of_ranks", [[0.0, 0]] * len(streams))[rank]
        else:
            self.random = _random_stream(self.settings.seed, self.processes, self.step)

    def start_span(self) -> dict:
        """This run's record of which processes trained from which step, this span added."""
        if not self.spans or self.spans[-1]["world_size"] != self.processes.world_size:
            self.spans = [*self.spans, {"from_step": self.step, "world_size": self.processes.world_size}]
        return {
            "world_size": self.processes.world_size,
            "batch_per_process": self.settings.batch,
            "processes": self.spans,
        }

    def learn(self, objective: Objective, trained: nn.Module, batches: Batches) -> None:
        """One optimiser step over `grad_accumulation` batches, and the EMA's update when it is due."""
        settings = self.settings
        self.optimiser.zero_grad(set_to_none=True)
        for _ in range(settings.grad_accumulation):
            loss = objective.loss(trained, batches.draw(self.random, settings.batch)) / settings.grad_accumulation
            loss.backward()
            self.running += loss.item()
        self.optimiser.step()
        self.step, self.count = self.step + 1, self.count + 1
        if self.step % settings.ema_every == 0:
            _update_ema(self.ema, self.network, min(settings.ema_decay, (1 + self.step) / (10 + self.step)))

    def evaluate(self, objective: Objective, held_out: Batch) -> tuple[float, float, bool]:
        """Score the EMA weights on the held-out windows (rank 0), log it with the training loss since the
        last evaluation (every rank's mean): the two losses, and whether the held-out one is the best yet."""
        train_loss = self.processes.mean(self.running / self.count)
        self.running, self.count = 0.0, 0
        if not self.processes.main:
            return train_loss, float("nan"), False
        with torch.no_grad():
            held_out_loss = objective.loss(self.ema, held_out).item()
        self.log.append({"step": self.step, "train_loss": train_loss, "held_out_loss": held_out_loss})
        improved = held_out_loss < self.best
        self.best = min(self.best, held_out_loss)
        return train_loss, held_out_loss, improved

    def ranks(self) -> list[tuple[dict, float, int]]:
        """Every process's random stream and summed losses, on rank 0 (what the resume state keeps)."""
        return self.processes.gather((self.random.bit_generator.state, self.running, self.count))

    def save_resume(self, ranks: list[tuple[dict, float, int]], dataset: Dataset, robot: str, path: Path) -> None:
        """What `--resume` needs to go on exactly: with the networks, optimiser and log, each
        process's random stream and the losses it summed since the last evaluation, by rank."""
        atomic_save(
            {
                "config": self.config,
                "dataset": dataset.fingerprint,
                "robot": robot,
                "network": self.network.state_dict(),
                "ema": self.ema.state_dict(),
                "optimiser": self.optimiser.state_dict(),
                "random_of_ranks": [stream for stream, _, _ in ranks],  # files before torchrun hold one, "random"
                "loss_sums_of_ranks": [[summed, steps] for _, summed, steps in ranks],
                "processes": self.spans,
                "step": self.step,
                "best": self.best,
                "log": self.log,
                "seconds": time.perf_counter() - self.started,
            },
            path,
        )
        self.saved = self.step


def train(
    kind: str,
    robot: envs.RobotSpec,
    preset: Preset,
    dataset: Dataset,
    out: Path,
    trajectory: str | None = None,
    resume: bool = False,
    progress: bool = True,
    overwrite: bool = False,
    device: str = "cpu",
    teacher: Path | None = None,
    guidance_boost: float = 1.0,
) -> Checkpoint:
    """Train one model into `out`. Files there that this run did not make (another run's
    checkpoint, curves or resume state) are replaced only with `overwrite`; `resume` continues
    the run whose `<name>.resume.pt` is there. The shipped checkpoints are never written.
    `device` "cuda" trains on the GPU (under torchrun, the local rank's); checkpoints hold CPU weights.
    `teacher`: the folder of the models a distilled model learns from (default: `out`), `guidance_boost`
    how many times the planner's guidance scale the sampler it learns guides with."""
    if kind != "distilled" and guidance_boost != 1:
        raise ValueError(f"the guidance boost is a distilled model's teacher's; {kind} learns from no teacher")
    learns_from = Teacher(Path(teacher or out), guidance_boost)
    trajectory = _trajectory_of(kind, trajectory)
    out = Path(out)
    dataset.check(robot)
    name = checkpoint_name(kind, trajectory)
    files = RunFiles.of(out, name)
    files.check(resume, overwrite)
    settings, horizon = preset.training[kind], preset.horizon(robot)
    processes = Processes.from_environment()
    device = processes.start(device)
    rows = Rows.of(robot, dataset, horizon, NoiseSchedule(preset.diffusion), device)
    objective = OBJECTIVES[kind](rows, trajectory, learns_from)
    batches = Batches(objective, dataset, processes)
    config = _recorded(preset, settings, objective)
    torch.manual_seed(settings.seed)
    network = build_network(kind, robot, horizon, trajectory, config).to(device)
    objective.start(network)
    run = _Run(network, settings, processes, config)
    held_out = batches.draw(np.random.default_rng(settings.seed + 1), settings.eval_windows, test=True)
    if resume and files.resume.is_file():
        run.restore(_resumable(files.resume, config, dataset, robot, settings.steps))
    elif resume and processes.main:
        print(f"no {files.resume} to resume from; starting afresh")
    record = run.start_span()
    if processes.main:
        out.mkdir(parents=True, exist_ok=True)
    run.started = time.perf_counter() - run.seconds
    bar = tqdm(
        total=settings.steps,
        initial=run.step,
        desc=f"train {robot.name} {name}" + (f" ({processes.world_size} processes)" if processes.several else ""),
        unit="step",
        disable=not (progress and processes.main),
    )
    trained = processes.wrap(network, device)
    network.train()
    with _CtrlC() as ctrl_c:
        while run.step < settings.steps:
            if ctrl_c.asked(processes):
                ranks = run.ranks()
                if processes.main and run.saved != run.step:
                    run.save_resume(ranks, dataset, robot.name, files.resume)
                bar.close()
                raise Interrupted(run.step, files.resume)
            run.learn(objective, trained, batches)
            bar.update()
            if run.step % settings.eval_every == 0 or run.step == settings.steps:
                train_loss, held_out_loss, improved = run.evaluate(objective, held_out)
                ranks = run.ranks()
                if not processes.main:
                    continue
                bar.set_postfix(train=f"{train_loss:.4f}", held_out=f"{held_out_loss:.4f}")
                if improved:
                    weights = copy.deepcopy(run.ema).cpu().state_dict()
                    Checkpoint(
                        kind,
                        robot.name,
                        horizon,
                        trajectory,
                        config,
                        Normaliser.for_robot(robot),
                        run.step,
                        run.best,
                        dataset.fingerprint,
                        weights,
                        objective.extra(),
                        record,
                    ).save(files.best)
                run.save_resume(ranks, dataset, robot.name, files.resume)
                _write_log(run.log, files.log)
    bar.close()
    if processes.main:
        _plot(run.log, files.plot, f"{robot.name} {name}")
    processes.stop()  # after rank 0 has written everything
    return Checkpoint.load(files.best)
