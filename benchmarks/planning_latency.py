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
from safediff.planning import METHODS, MPC_METHODS, NEEDS_DYNAMICS, Planner, PlannerConfig, make_planner
from safediff.planning.base import bind_environments
from safediff.planning.methods import with_method_sampler
from safediff.reproduce.cells import recorded_settings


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


def control_step_parts(models: Models, config: PlannerConfig, steps: int) -> tuple[float, dict[str, float]]:
    """The median warm-started control step, and the median of each of its stages, in seconds."""
    env = envs.load(models.robot.name, "dynamic", task_kwargs={"random": 0})
    planner = make_planner(models, config, [0])
    bind_environments(planner, [env])
    observation = env.reset().observation
    totals, parts, first = [], {}, True
    while len(totals) < steps:
        action = planner.act([observation])[0]
        if not first:  # an episode's first step denoises from noise; the rest are warm starts
            totals.append(sum(planner.last.timings.values()))
            for name, seconds in planner.last.timings.items():
                parts.setdefault(name, []).append(seconds)
        time_step = env.step(action)
        first = time_step.last()
        if first:
            observation = env.reset().observation
            planner.reset()
        else:
            observation = time_step.observation
    return float(np.median(totals)), {name: float(np.median(values)) for name, values in parts.items()}


def bare_passes(models: Models, config: PlannerConfig, repeats: int = 30) -> float:
    """Seconds of the network passes in one warm-started control step, without the planner around them."""
    planner, device = Planner(models, config, [0]), models.device
    x = torch.randn(config.batch, models.horizon, planner.channels).to(device)
    goal = torch.zeros(config.batch, 2, device=device)
    steps = torch.zeros(config.batch, dtype=torch.long, device=device)
    passes = planner.warm_start.warm_passes
    guided = sum(planner.guidance.active(remaining) for remaining in range(passes)) * config.guide_steps

    def once() -> None:
        with torch.no_grad():
            for _ in range(passes):
                planner.unet(x, steps)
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


def evaluation_throughput(models: Models, config: PlannerConfig, episodes: int, steps: int) -> tuple[float, float]:
    """Episode-steps per second with `episodes` planned together, and with one."""
    rates = []
    for count in (episodes, 1):
        environments = [envs.load(models.robot.name, "dynamic", task_kwargs={"random": s}) for s in range(count)]
        observations = [env.reset().observation for env in environments]
        planner = make_planner(models, config, list(range(count)))
        bind_environments(planner, environments)
        planner.act(observations)
        start = time.perf_counter()
        for _ in range(steps):
            actions = planner.act(observations)
            for e, env in enumerate(environments):
                time_step = env.step(actions[e])
                observations[e] = env.reset().observation if time_step.last() else time_step.observation
        rates.append(count * steps / (time.perf_counter() - start))
    return rates[0], rates[1]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--checkpoints", type=Path, help="folder with one checkpoint folder per robot (default: the shipped models)"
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
    parser.add_argument("--device", choices=DEVICES, default="cpu", help=DEVICE_HELP)
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args(argv)
    try:
        device = torch_device(args.device)  # refused before any work
    except ValueError as error:
        parser.error(str(error))
    config = with_method_sampler(
        PlannerConfig(
            method=args.method,
            batch=args.batch,
            warm_start=args.warm_start,
            guide_steps=args.guide_steps,
            trace=not args.eager,
        ).with_settings(**parse_settings(args.setting))
    )
    print(
        f"device {describe(device)}; torch threads: {torch.get_num_threads()}; method {config.method}, "
        f"B = {config.batch}, sampler "
        f"{config.denoising.sampler}, {config.guide_steps} guide steps, {'eager' if args.eager else 'traced'}"
    )
    record = {
        "threads": torch.get_num_threads(),
        "device": describe(device),
        "settings": recorded_settings(config),
        "robots": {},
    }
    for robot in envs.ROBOTS:
        folder = checkpoint_root(args.checkpoints) / robot
        if not folder.is_dir():
            print(f"\n{robot}: no models in {folder}, skipped (--checkpoints names the folder of every robot's)")
            continue
        models = Models.load(folder, robot, "states", dynamics=args.method in NEEDS_DYNAMICS).to(device)
        total, parts = control_step_parts(models, config, args.steps)
        split = ", ".join(f"{name} {seconds * 1e3:.1f} ms ({seconds / total:.0%})" for name, seconds in parts.items())
        print(f"\n{robot}: median control step {total * 1e3:.1f} ms; medians of its stages: {split}")
        numbers = {"step_ms": total * 1e3, "stages_ms": {name: seconds * 1e3 for name, seconds in parts.items()}}
        if config.method not in MPC_METHODS:  # the MPC methods run no diffusion network
            bare = bare_passes(models, config)
            print(f"  bare network passes in it: {bare * 1e3:.1f} ms; step / bare passes = {total / bare:.2f}")
            numbers |= {"bare_passes_ms": bare * 1e3, "step_over_bare": total / bare}
        together, alone = evaluation_throughput(models, config, args.episodes, max(3, args.steps // 5))
        print(
            f"  evaluation: {together:.1f} episode-steps/s with {args.episodes} episodes together, {alone:.1f} one at "
            f"a time ({together / alone:.1f}x)"
        )
        record["robots"][robot] = numbers | {
            "episode_steps_per_s": {"together": together, "alone": alone, "episodes": args.episodes}
        }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
