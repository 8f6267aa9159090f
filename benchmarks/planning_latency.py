"""Planning latency per control step, split into its parts, against the bare network passes it contains.

One episode of the dynamic scenario, B plans, warm start: the median over warm-started control
steps (an episode's first step, which starts from noise, is left out) of the whole step and of
each of its stages, next to the time of the same number of bare U-Net forward passes and value
forward+backward passes (the ratio shows the planner's overhead). Also the throughput of batched
evaluation: episode-steps per second for many episodes planned together against one at a time.

    python benchmarks/planning_latency.py [--method feasible] [--steps 30] [--episodes 100]
        [--setting sampler=ddpm ...] [--device cuda] [--json FILE]

On a GPU (`--device cuda`) the networks and the planner's tensors are there, the episodes' MuJoCo
on the CPU; each stage waits for its kernels before it is timed (`StageTimer`).
"""

from __future__ import annotations

import argparse
import ast
import json
import time
from pathlib import Path

import numpy as np
import torch

import envs
from safediff.devices import DEVICE_HELP, DEVICES, describe, torch_device
from safediff.paths import checkpoint_root
from safediff.models.checkpoint import Models
from safediff.planning import METHODS, WITHOUT_DIFFUSION, NEEDS_DYNAMICS, Planner, PlannerConfig, make_planner
from safediff.planning.base import bind_environments
from safediff.planning.methods import with_method_defaults
from safediff.evaluation.records import recorded_settings


def parse_settings(items: list[str]) -> dict:
    """NAME=VALUE items; a value is read as a Python literal where it is one (2, 0.5, True), else as text."""
    settings = {}
    for item in items:
        name, equals, value = item.partition("=")
        if not equals:
            raise SystemExit(f"--setting takes NAME=VALUE items, got {item!r}")
        try:
            settings[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            settings[name] = value
    return settings


class Episode:
    """One planner driving `count` episodes of the dynamic scenario (seeds 0..count-1) together.

    As in evaluation (`run_episodes`), an episode that ends leaves the batch, so a batched step
    starts from noise only when they all start; with `restart` (one episode, for the latency) an
    episode that ends starts again at once, and its first step is not a warm start."""

    def __init__(self, models: Models, config: PlannerConfig, count: int, restart: bool = False):
        self.models, self.restart = models, restart
        self.environments = [envs.load(models.robot.name, "dynamic", task_kwargs={"random": s}) for s in range(count)]
        self.planner = make_planner(models, config, list(range(count)))
        bind_environments(self.planner, self.environments)
        self.start()

    def start(self) -> None:
        self.observations = {e: env.reset().observation for e, env in enumerate(self.environments)}
        self.planner.reset()
        self.warm = False  # the next step starts from noise

    def step(self) -> tuple[int, bool]:
        """One control step of every running episode: how many stepped, and whether the step was warm-started."""
        if not self.observations:
            self.start()
        running, warm = list(self.observations), self.warm
        actions = self.planner.act([self.observations[e] for e in running], running)
        self.warm = True
        for e, action in zip(running, actions):
            time_step = self.environments[e].step(action)
            if not time_step.last():
                self.observations[e] = time_step.observation
            elif self.restart:
                self.observations[e] = self.environments[e].reset().observation
                self.planner.reset([e])
                self.warm = False
            else:
                del self.observations[e]
        return len(running), warm


def control_step_parts(
    models: Models, configs: list[PlannerConfig], steps: int
) -> list[tuple[float, dict[str, float]]]:
    """For each configuration, the median warm-started control step of one episode and the median of
    each of its stages, in seconds; the configurations take one step each in turn, so the machine's
    drift falls on all alike."""
    runs = [Episode(models, config, 1, restart=True) for config in configs]
    totals: list[list[float]] = [[] for _ in configs]
    parts: list[dict[str, list[float]]] = [{} for _ in configs]
    while min(map(len, totals)) < steps:
        for run, total, part in zip(runs, totals, parts):
            if run.step()[1]:  # an episode's first step denoises from noise; the rest are warm starts
                timings = run.planner.last.timings
                total.append(sum(timings.values()))
                for name, seconds in timings.items():
                    part.setdefault(name, []).append(seconds)
    return [
        (float(np.median(total)), {name: float(np.median(v)) for name, v in part.items()})
        for total, part in zip(totals, parts)
    ]


def bare_passes(models: Models, config: PlannerConfig, repeats: int = 30) -> float:
    """Seconds of the network passes in one warm-started control step, without the planner around them."""
    planner, device = Planner(models, config, [0]), models.device
    x = torch.randn(config.batch, models.horizon, planner.channels).to(device)
    goal = torch.zeros(config.batch, 2, device=device)
    steps = torch.zeros(config.batch, dtype=torch.long, device=device)
    passes, distilled = planner.warm_start.warm_passes, planner.denoiser.distilled
    guided = 0 if distilled else sum(map(planner.guidance.active, range(passes))) * config.guide_steps

    def once() -> None:
        with torch.no_grad():
            for _ in range(passes):
                planner.unet(x, steps) if distilled is None else distilled(x, goal)
            planner.value(x[..., : planner.state_dim], goal, steps)
        for _ in range(guided):
            point = x.detach().requires_grad_(True)
            torch.autograd.grad(planner.value(point[..., : planner.state_dim], goal, steps).sum(), point)

    once()
    synchronise(device)
    start = time.perf_counter()
    for _ in range(repeats):
        once()
    synchronise(device)
    return (time.perf_counter() - start) / repeats


def synchronise(device: torch.device) -> None:
    """Wait for the GPU's kernels, so that the clock reads their time."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def evaluation_throughput(
    models: Models, configs: list[PlannerConfig], episodes: int, steps: int, rounds: int = 3
) -> list[tuple[float, float]]:
    """For each configuration, episode-steps per second with `episodes` planned together and with one:
    `rounds` blocks of `steps` control steps each, the configurations' blocks in turn, after the first
    step (from noise), which is not timed."""
    rates = []
    for count in (episodes, 1):
        runs = [Episode(models, config, count) for config in configs]
        for run in runs:
            run.step()
        seconds, stepped = [0.0] * len(runs), [0] * len(runs)
        for _ in range(rounds):
            for i, run in enumerate(runs):
                start = time.perf_counter()
                for _ in range(steps):
                    stepped[i] += run.step()[0]
                seconds[i] += time.perf_counter() - start
        rates.append([n / s for n, s in zip(stepped, seconds)])
    return list(zip(*rates))


def report(title: str, numbers: dict) -> None:
    total = numbers["step_ms"]
    split = ", ".join(f"{name} {ms:.1f} ms ({ms / total:.0%})" for name, ms in numbers["stages_ms"].items())
    print(f"\n{title}: median control step {total:.1f} ms; medians of its stages: {split}")
    if "bare_passes_ms" in numbers:
        print(
            f"  bare network passes in it: {numbers['bare_passes_ms']:.1f} ms; step / bare passes = "
            f"{numbers['step_over_bare']:.2f}"
        )
    rate = numbers["episode_steps_per_s"]
    print(
        f"  evaluation: {rate['together']:.1f} episode-steps/s with {rate['episodes']} episodes together, "
        f"{rate['alone']:.1f} one at a time ({rate['together'] / rate['alone']:.1f}x)"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--checkpoints", type=Path, help="folder with one checkpoint folder per robot (default: the shipped models)"
    )
    parser.add_argument(
        "--robot", nargs="+", choices=sorted(envs.ROBOTS), help="the robots measured (default: every one with models)"
    )
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=100)
    defaults = PlannerConfig()
    parser.add_argument("--batch", type=int, default=defaults.batch)
    parser.add_argument("--warm-start", type=int, default=defaults.warm_start)
    parser.add_argument("--guide-steps", type=int, default=defaults.guide_steps)
    parser.add_argument("--eager", action="store_true", help="plain PyTorch modules instead of traced TorchScript")
    parser.add_argument("--method", choices=METHODS, default=PlannerConfig.method)
    parser.add_argument(
        "--setting",
        nargs="+",
        default=[],
        metavar="NAME=VALUE",
        help="any other planner setting, as `safediff evaluate` names it: sampler=ddpm ddim_steps=2",
    )
    parser.add_argument(
        "--baseline",
        nargs="+",
        metavar="NAME=VALUE",
        help="settings of a second configuration measured beside the first, step for step, and the ratios of the "
        "two: sampler=ddpm gives feasible as it planned before DDIM",
    )
    parser.add_argument("--device", choices=DEVICES, default="cpu", help=DEVICE_HELP)
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args(argv)
    try:
        device = torch_device(args.device)  # refused before any work
    except ValueError as error:
        parser.error(str(error))
    given = PlannerConfig(
        method=args.method,
        batch=args.batch,
        warm_start=args.warm_start,
        guide_steps=args.guide_steps,
        trace=not args.eager,
    ).with_settings(**parse_settings(args.setting))
    given_configs = [given, *([given.with_settings(**parse_settings(args.baseline))] if args.baseline else [])]
    print(
        f"device {describe(device)}; torch threads: {torch.get_num_threads()}; method {given.method}, "
        f"B = {given.batch}, {given.guide_steps} guide steps, {'eager' if args.eager else 'traced'}"
        + (f"; baseline: {' '.join(args.baseline)}" if args.baseline else "")
    )
    record = {"threads": torch.get_num_threads(), "device": describe(device), "robots": {}}
    for robot in args.robot or envs.ROBOTS:
        folder = checkpoint_root(args.checkpoints) / robot
        if not folder.is_dir():
            print(f"\n{robot}: no models in {folder}, skipped (--checkpoints names the folder of every robot's)")
            continue
        models = Models.load(folder, robot, "states", dynamics=args.method in NEEDS_DYNAMICS).to(device)
        # each resolved to its method's sampler where it names none, as these models have it
        configs = [with_method_defaults(each, models) for each in given_configs]
        config = configs[0]
        print(f"\n{robot}: sampler {' against '.join(c.denoising.sampler for c in configs)}")
        measured = [{"settings": recorded_settings(each)} for each in configs]
        for numbers, (total, parts) in zip(measured, control_step_parts(models, configs, args.steps)):
            numbers |= {"step_ms": total * 1e3, "stages_ms": {name: seconds * 1e3 for name, seconds in parts.items()}}
        if config.method not in WITHOUT_DIFFUSION:  # the MPC methods run no diffusion network
            for numbers, each in zip(measured, configs):
                bare = bare_passes(models, each) * 1e3
                numbers |= {"bare_passes_ms": bare, "step_over_bare": numbers["step_ms"] / bare}
        rates = evaluation_throughput(models, configs, args.episodes, max(3, args.steps // 5))
        for numbers, (together, alone) in zip(measured, rates):
            numbers["episode_steps_per_s"] = {"together": together, "alone": alone, "episodes": args.episodes}
        for title, numbers in zip((robot, f"{robot}, baseline"), measured):
            report(title, numbers)
        record["robots"][robot] = measured[0]
        if args.baseline:
            baseline = measured[1]
            ratios = {
                "step": baseline["step_ms"] / measured[0]["step_ms"],
                "together": measured[0]["episode_steps_per_s"]["together"]
                / baseline["episode_steps_per_s"]["together"],
            }
            print(
                f"  against the baseline: control step {ratios['step']:.2f}x faster, evaluation "
                f"{ratios['together']:.2f}x"
            )
            record["robots"][robot] |= {"baseline": baseline, "speed_up": ratios}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
