"""The potential field on development seeds, by a plain batched loop over `envs.load` (no safediff machinery).

    python examples/potential_field/development.py                     # both robots, static and dynamic, 1000-1049
    python examples/potential_field/development.py --robots point_mass --scenarios dynamic --first 1000 --episodes 10

Prints each robot and scenario's outcomes with the success rate's 95 % Wilson interval. The gains were tuned on
these seeds (1000-1049), never on 0-99, which the results use.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

import envs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from safediff_potential_field import PotentialField  # noqa: E402


def run(planner: PotentialField, robot: str, scenario: str, seeds: list[int]) -> list[tuple[str, int]]:
    """Each seed's outcome and control steps, the episodes stepped together and planned in one batch."""
    environments = [envs.load(robot, scenario, task_kwargs={"random": seed}) for seed in seeds]
    planner.reset(envs.robot_spec(robot), seeds)
    observations = [env.reset().observation for env in environments]
    outcomes: dict[int, tuple[str, int]] = {}
    active = list(range(len(seeds)))
    while active:
        actions = planner.act([observations[e] for e in active], active)
        for action, e in zip(actions, active):
            step = environments[e].step(action)
            observations[e] = step.observation
            if step.last():
                outcomes[e] = (environments[e].task.outcome.value, environments[e].task.steps)
        active = [e for e in active if e not in outcomes]
    return [outcomes[e] for e in range(len(seeds))]


def wilson(successes: int, episodes: int, z: float = 1.96) -> tuple[float, float]:
    rate = successes / episodes
    centre = (rate + z**2 / (2 * episodes)) / (1 + z**2 / episodes)
    half = z / (1 + z**2 / episodes) * np.sqrt(rate * (1 - rate) / episodes + z**2 / (4 * episodes**2))
    return max(0.0, centre - half), min(1.0, centre + half)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", default=["point_mass", "quadrotor2d"])
    parser.add_argument("--scenarios", nargs="+", default=["static", "dynamic"])
    parser.add_argument("--first", type=int, default=1000, help="the first seed")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--verbose", action="store_true", help="print every seed's outcome")
    arguments = parser.parse_args()
    seeds = list(range(arguments.first, arguments.first + arguments.episodes))
    planner = PotentialField()
    for robot in arguments.robots:
        for scenario in arguments.scenarios:
            start = time.perf_counter()
            episodes = run(planner, robot, scenario, seeds)
            counts = collections.Counter(outcome for outcome, _ in episodes)
            limit = envs.robot_spec(robot).episode_steps  # a failure counts as the episode limit, as safediff's
            steps = np.mean([steps if outcome == "success" else limit for outcome, steps in episodes])
            low, high = wilson(counts["success"], len(seeds))
            print(
                f"{robot} {scenario} seeds {seeds[0]}-{seeds[-1]}: success {counts['success'] / len(seeds):.2f} "
                f"[{low:.2f}, {high:.2f}], collisions {counts['collision']}, out of bounds {counts['out_of_bounds']}, "
                f"timeouts {counts['timeout']}, mean timesteps {steps:.1f} ({time.perf_counter() - start:.0f} s)",
                flush=True,
            )
            if arguments.verbose:
                print("  " + " ".join(f"{s}:{o[0]}" for s, (o, _) in zip(seeds, episodes)), flush=True)


if __name__ == "__main__":
    main()
