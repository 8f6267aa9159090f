"""Training of the three models on an offline dataset, in one loop.

- diffusion: windows of H steps (states, or states and actions) are noised to a random step
  k and the U-Net learns to predict the noise or the clean window (config). As in Diffuser,
  the first state is given clean (the planner fixes it to the current state), so it is
  neither noised nor part of the loss.
- value: V(tau^k, g) learns R_g(tau) = -sum_t |p_t - g|^2 of the clean window from its noised
  states (paper eq. 17). Each window is paired with a fresh goal at every draw: the reward
  is a known function of positions and goal, and the planner meets goals anywhere, while a
  dataset goal is only where a random walk happened to be heading. Half the goals are
  uniform over the arena; half lie near the window's own path (a point of it plus 1 m of
  Gaussian spread), because uniform goals alone are almost never close to a window, and
  close to the goal is where the planner needs the value to be precise. The network learns
  -sqrt(-R_g / H) / arena, minus the root-mean-square distance to the goal in arena units:
  a strictly increasing function of R_g (same ranking of plans, gradients in the same
  direction), in [-2.9, 0]. Squared distances span three orders of magnitude over the
  arena, and a network fitted to them by squared error was measured to be imprecise near
  the goal (RMSE 0.08 where the values themselves average 0.085), which is where it matters.
- inverse-dynamics: a_t from (s_t, s_t+1) of consecutive rows.
- dynamics: s_t+1 from (s_t, a_t) of consecutive rows, the forward model.

Every `eval_every` steps the EMA weights are scored on fixed held-out windows; the best are
kept in `<name>.pt`, and `<name>.resume.pt` holds what `--resume` needs. Both are written
atomically, with a CSV log of the losses and, at the end, a PNG of the curves. Ctrl-C stops
the run at the end of the step it interrupts and writes the resume state of that step first
(`Interrupted`), so no step is lost and `--resume` goes on as if there had been no stop.

Under `torchrun` every process trains on its shard of the windows with its own random stream
(rank 0's is a single process's), DistributedDataParallel averages the gradients, and rank 0
alone scores, writes and reports (`safediff.distributed`). The checkpoint's `training` record
says how many processes trained it from which step; a run resumes with any number of them
(with the same number each process continues its own stream, with another each starts a
stream of its own from the seed, its rank and the step).
"""

from __future__ import annotations

import copy
import csv
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

import envs
from safediff import figures
from safediff.checkpoint import Checkpoint, atomic_save, build_network, checkpoint_name, read
from safediff.config import MODEL_KINDS, TRAJECTORY_KINDS, Preset
from safediff.data import Dataset
from safediff.diffusion import NoiseSchedule
from safediff.distributed import Processes
from safediff.normaliser import Normaliser
from safediff.paths import check_output_folder, check_replaceable


TRANSITION_KINDS = ("inverse-dynamics", "dynamics")  # models of one transition (s_t, a_t, s_t+1)
NEAR_GOAL_SPREAD = 1.0  # m, spread of the value model's goals drawn near a window's path
VALUE_TARGET = "-sqrt(mean_t |p_t - g|^2) / arena"  # a strictly increasing function of R_g for a fixed H


class Batches:
    """Draws training batches and the fixed held-out batch for one model kind."""

    def __init__(
        self,
        kind: str,
        robot: envs.RobotSpec,
        dataset: Dataset,
        horizon: int,
        trajectory: str | None,
        schedule: NoiseSchedule,
        device: torch.device,
        processes: Processes = Processes(),
    ):
        self.kind, self.robot, self.horizon, self.trajectory, self.schedule, self.device = (
            kind,
            robot,
            horizon,
            trajectory,
            schedule,
            device,
        )
        normaliser = Normaliser.for_robot(robot)
        self.states = torch.as_tensor(
            normaliser.normalise(dataset.states.astype(np.float64), "state"), dtype=torch.float32, device=device
        )
        self.actions = torch.as_tensor(
            normaliser.normalise(dataset.actions.astype(np.float64), "action"), dtype=torch.float32, device=device
        )
        self.positions = torch.as_tensor(
            dataset.states[:, list(robot.position_indices)], dtype=torch.float32, device=device
        )
        length = 2 if kind in TRANSITION_KINDS else horizon
        # Each process trains on its own shard of the windows; all score the same held-out ones.
        self.train_windows = dataset.windows(length, test=False)[processes.rank :: processes.world_size]
        self.test_windows = dataset.windows(length, test=True)
        if len(self.train_windows) == 0 or len(self.test_windows) == 0:
            raise ValueError(
                f"dataset has no windows of {length} steps in its train or test split; collect more or longer "
                "trajectories"
            )

    def draw(self, random: np.random.Generator, size: int, test: bool = False) -> dict[str, torch.Tensor]:
        windows = self.test_windows if test else self.train_windows
        first = torch.as_tensor(random.choice(windows, size=size), device=self.device)
        generator = torch.Generator().manual_seed(int(random.integers(2**62)))
        if self.kind in TRANSITION_KINDS:
            return {"state": self.states[first], "next_state": self.states[first + 1], "action": self.actions[first]}
        rows = first[:, None] + torch.arange(self.horizon, device=self.device)
        batch = {"steps": torch.randint(0, self.schedule.steps, (size,), generator=generator).to(self.device)}
        if self.kind == "diffusion":
            x0 = self.states[rows]
            if self.trajectory == "states-actions":
                x0 = torch.cat([x0, self.actions[rows]], dim=-1)
            batch.update(x0=x0, noise=torch.randn(x0.shape, generator=generator).to(self.device))
        else:
            goal = torch.as_tensor(self._goals(random, first.cpu().numpy()), dtype=torch.float32, device=self.device)
            distance = ((self.positions[rows] - goal[:, None]) ** 2).sum(-1)
            states = self.states[rows]
            batch.update(
                states=states,
                goal=goal / self.robot.arena,  # the goal in the units of normalised positions
                target=-distance.mean(-1).sqrt() / self.robot.arena,
                noise=torch.randn(states.shape, generator=generator).to(self.device),
            )
        return batch

    def _goals(self, random: np.random.Generator, first: np.ndarray) -> np.ndarray:
        """Half uniform over the arena, half near a point of the window's own path."""
        arena = self.robot.arena
        uniform = random.uniform(-arena, arena, size=(len(first), 2))
        on_path = (
            self.positions[torch.as_tensor(first + random.integers(self.horizon, size=len(first)), device=self.device)]
            .cpu()
            .numpy()
        )
        near = np.clip(on_path + random.normal(0.0, NEAR_GOAL_SPREAD, size=uniform.shape), -arena, arena)
        return np.where(random.random(len(first))[:, None] < 0.5, near, uniform)

    def loss(self, network: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.kind == "inverse-dynamics":
            return ((network(batch["state"], batch["next_state"]) - batch["action"]) ** 2).mean()
        if self.kind == "dynamics":
            return ((network(batch["state"], batch["action"]) - batch["next_state"]) ** 2).mean()
        if self.kind == "value":
            noisy = self.schedule.noise(batch["states"], batch["steps"], batch["noise"])
            return ((network(noisy, batch["goal"], batch["steps"]) - batch["target"]) ** 2).mean()
        x0, noise, steps = batch["x0"], batch["noise"], batch["steps"]
        noisy = self.schedule.noise(x0, steps, noise)
        state_dim = self.robot.state_dim
        noisy[:, 0, :state_dim] = x0[:, 0, :state_dim]
        error = (network(noisy, steps) - self.schedule.target(x0, noise)) ** 2
        given = torch.zeros_like(error, dtype=torch.bool)
        given[:, 0, :state_dim] = True
        return error[~given].mean()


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


def _plot(log: list[dict], path: Path, title: str) -> None:
    figure, axis = figures.pyplot().subplots(figsize=(6, 4))
    steps = [row["step"] for row in log]
    axis.plot(steps, [row["train_loss"] for row in log], label="train")
    axis.plot(steps, [row["held_out_loss"] for row in log], label="held out (EMA)")
    axis.set(xlabel="step", ylabel="loss", yscale="log", title=title)
    axis.legend()
    figures.save(figure, path)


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
) -> Checkpoint:
    """Train one model into `out`. Files there that this run did not make (another run's
    checkpoint, curves or resume state) are replaced only with `overwrite`; `resume` continues
    the run whose `<name>.resume.pt` is there. The shipped checkpoints are never written."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; valid kinds: {list(MODEL_KINDS)}")
    if kind == "diffusion" and trajectory not in TRAJECTORY_KINDS:
        raise ValueError(
            f"a diffusion model needs a trajectory kind out of {list(TRAJECTORY_KINDS)}, got {trajectory!r}"
        )
    out = Path(out)
    dataset.check(robot)
    trajectory = trajectory if kind == "diffusion" else None
    name = checkpoint_name(kind, trajectory)
    best_path, resume_path, log_path, plot_path = (
        out / f"{name}{suffix}" for suffix in (".pt", ".resume.pt", ".csv", ".png")
    )
    check_output_folder(out, "checkpoint folder")
    if not (resume and resume_path.is_file()):
        check_replaceable(
            [best_path, resume_path, log_path, plot_path],
            f"training {name} into {out}",
            overwrite,
            f"add --resume to continue the run in {resume_path}" if resume_path.is_file() else "",
        )
    settings = preset.training[kind]
    horizon = preset.horizon(robot)
    processes = Processes.from_environment()
    device = processes.start()
    config = {
        "preset": preset.name,
        "unet": asdict(preset.unet),
        "value": asdict(preset.value),
        "inverse_dynamics": asdict(preset.inverse_dynamics),
        "diffusion": asdict(preset.diffusion),
        "training": asdict(settings),
    }
    if kind == "dynamics":  # only here, so that runs of the other kinds resume as before
        config["dynamics"] = asdict(preset.dynamics)
    schedule = NoiseSchedule(preset.diffusion)
    batches = Batches(kind, robot, dataset, horizon, trajectory, schedule, device, processes)
    torch.manual_seed(settings.seed)
    network = build_network(kind, robot, horizon, trajectory, config).to(device)
    ema = copy.deepcopy(network).requires_grad_(False)
    optimiser = torch.optim.Adam(network.parameters(), lr=settings.learning_rate)
    random = _random_stream(settings.seed, processes)
    held_out = batches.draw(np.random.default_rng(settings.seed + 1), settings.eval_windows, test=True)
    step, best, log, seconds, spans, saved = 0, float("inf"), [], 0.0, [], None
    running, count = 0.0, 0
    if resume and resume_path.is_file():
        state = read(resume_path)
        if (
            _without_steps(state["config"]) != _without_steps(config)
            or state["dataset"] != dataset.fingerprint
            or state["robot"] != robot.name
        ):
            raise ValueError(
                f"{resume_path} was made with another configuration, robot or dataset; remove it or train without "
                "--resume"
            )
        if state["step"] > settings.steps:
            raise ValueError(f"{resume_path} is at step {state['step']}, past the {settings.steps} steps asked for")
        network.load_state_dict(state["network"])
        ema.load_state_dict(state["ema"])
        optimiser.load_state_dict(state["optimiser"])
        step, best, log, seconds = state["step"], state["best"], state["log"], state["seconds"]
        saved = step
        spans = state.get("processes", [{"from_step": 0, "world_size": 1}])
        streams = state["random_of_ranks"] if "random_of_ranks" in state else [state["random"]]
        if len(streams) == processes.world_size:
            random.bit_generator.state = streams[processes.rank]
            running, count = state.get("loss_sums_of_ranks", [[0.0, 0]] * len(streams))[processes.rank]
        else:
            random = _random_stream(settings.seed, processes, step)
    elif resume and processes.main:
        print(f"no {resume_path} to resume from; starting afresh")
    if not spans or spans[-1]["world_size"] != processes.world_size:
        spans = [*spans, {"from_step": step, "world_size": processes.world_size}]
    record = {"world_size": processes.world_size, "batch_per_process": settings.batch, "processes": spans}
    if processes.main:
        out.mkdir(parents=True, exist_ok=True)
    extra = {"target": VALUE_TARGET, "goal_scale": 1.0 / robot.arena} if kind == "value" else {}
    started = time.perf_counter() - seconds
    bar = tqdm(
        total=settings.steps,
        initial=step,
        desc=f"train {robot.name} {name}" + (f" ({processes.world_size} processes)" if processes.several else ""),
        unit="step",
        disable=not (progress and processes.main),
    )
    trained = processes.wrap(network, device)

    def save_resume(ranks: list[tuple[dict, float, int]]) -> None:
        """What `--resume` needs to go on exactly: with the networks, optimiser and log, each
        process's random stream and the losses it summed since the last evaluation, by rank."""
        atomic_save(
            {
                "config": config,
                "dataset": dataset.fingerprint,
                "robot": robot.name,
                "network": network.state_dict(),
                "ema": ema.state_dict(),
                "optimiser": optimiser.state_dict(),
                "random_of_ranks": [stream for stream, _, _ in ranks],  # files before torchrun hold one, "random"
                "loss_sums_of_ranks": [[summed, steps] for _, summed, steps in ranks],
                "processes": spans,
                "step": step,
                "best": best,
                "log": log,
                "seconds": time.perf_counter() - started,
            },
            resume_path,
        )

    network.train()
    with _CtrlC() as ctrl_c:
        while step < settings.steps:
            if ctrl_c.asked(processes):
                ranks = processes.gather((random.bit_generator.state, running, count))
                if processes.main and saved != step:
                    save_resume(ranks)
                bar.close()
                raise Interrupted(step, resume_path)
            optimiser.zero_grad(set_to_none=True)
            for _ in range(settings.grad_accumulation):
                loss = batches.loss(trained, batches.draw(random, settings.batch)) / settings.grad_accumulation
                loss.backward()
                running += loss.item()
            optimiser.step()
            step, count = step + 1, count + 1
            if step % settings.ema_every == 0:
                _update_ema(ema, network, min(settings.ema_decay, (1 + step) / (10 + step)))
            bar.update()
            if step % settings.eval_every == 0 or step == settings.steps:
                train_loss = processes.mean(running / count)
                running, count = 0.0, 0
                ranks = processes.gather((random.bit_generator.state, running, count))
                if not processes.main:
                    continue
                with torch.no_grad():
                    held_out_loss = batches.loss(ema, held_out).item()
                log.append({"step": step, "train_loss": train_loss, "held_out_loss": held_out_loss})
                bar.set_postfix(train=f"{train_loss:.4f}", held_out=f"{held_out_loss:.4f}")
                if held_out_loss < best:
                    best = held_out_loss
                    Checkpoint(
                        kind,
                        robot.name,
                        horizon,
                        trajectory,
                        config,
                        Normaliser.for_robot(robot),
                        step,
                        best,
                        dataset.fingerprint,
                        copy.deepcopy(ema).cpu().state_dict(),
                        extra,
                        record,
                    ).save(best_path)
                save_resume(ranks)
                saved = step
                with open(log_path, "w", newline="") as file:
                    writer = csv.DictWriter(file, fieldnames=["step", "train_loss", "held_out_loss"])
                    writer.writeheader()
                    writer.writerows(log)
    bar.close()
    if processes.main:
        _plot(log, plot_path, f"{robot.name} {name}")
    processes.stop()  # after rank 0 has written everything
    return Checkpoint.load(best_path)


def _random_stream(seed: int, processes: Processes, step: int = 0) -> np.random.Generator:
    """Rank 0 of a fresh run draws what a single process draws; every other stream is its own."""
    if processes.rank == 0 and step == 0:
        return np.random.default_rng(seed)
    return np.random.default_rng((seed, processes.rank, step))
