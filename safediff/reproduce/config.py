"""What a reproduction covers: which robots, trajectory kinds, methods and episodes, and its presets."""

from __future__ import annotations

from dataclasses import dataclass

import envs

from safediff.config import PAPER_ROBOTS
from safediff.planning.methods import BUILT_IN


TRAJECTORY_LABELS = {"states": "w/ ID", "states-actions": "w/o ID"}
# The package's own methods, in the registry's order (baselines first); never one installed from outside.
SAFETY_METHODS = tuple(method.name for method in BUILT_IN)


@dataclass(frozen=True)
class ReproduceConfig:
    name: str
    episodes: int  # per Table III and Fig. 2 cell (the paper: 100)
    sweep_episodes: int  # per Fig. 1 cell
    robots: tuple[str, ...] = PAPER_ROBOTS  # any registered robot; one without paper numbers gets rows without them
    trajectories: tuple[str, ...] = tuple(TRAJECTORY_LABELS)  # trajectory kinds of Table III
    sweep_robots: tuple[str, ...] | None = (
        None  # robots of Fig. 1 (None: `robots`; empty: no Fig. 1); its sweep is the longest part
    )
    scales: tuple[float, ...] = (1, 10, 100, 1000, 10000)
    batches: tuple[int, ...] = (1, 2, 4, 8, 16)
    max_steps: int | None = None  # shorter episodes than the protocol's (tests); None: the robot's limit
    safety_methods: tuple[str, ...] = SAFETY_METHODS  # columns of the safety table
    videos: bool = True  # one rollout video per robot and method in the report (index.html)
    selections: tuple[str, ...] = ("unmoved",)  # a further Table III for each, beside the paper's selection
    # Beyond the paper: every safety method on harder scenarios (the stress table), and on the
    # dynamic scenario with the simulated robot perturbed behind the planner's back (the robustness
    # table), each condition NAME=VALUE items as `safediff evaluate --perturb` takes them.
    stress_scenarios: tuple[str, ...] = ()
    stress_episodes: int | None = None  # per stress cell; None: `episodes`
    perturbations: tuple[str, ...] = ()
    robustness_methods: tuple[str, ...] | None = None  # None: `safety_methods`
    robustness_episodes: int | None = None  # per robustness cell; None: `episodes`
    layouts: str | None = None  # a layouts file: every safety method on its layouts (the layouts table)
    perturb: tuple[str, ...] = ()  # NAME=VALUE items: every cell's simulated robot perturbed (model mismatch)

    @property
    def perturbation(self) -> envs.Perturbation:
        return envs.Perturbation.parse(self.perturb)

    @property
    def methods_of_robustness(self) -> tuple[str, ...]:
        return self.safety_methods if self.robustness_methods is None else self.robustness_methods

    def label(self, episodes: int) -> str:
        """Said on the table and every figure, so a shorter run is never mistaken for the protocol."""
        return f"{episodes} episodes per cell" + (
            "" if episodes == 100 else f" ({self.name}: fewer than the protocol's 100)"
        )


# What a reproduction left out where these are at their defaults: its record (reproduce.json) holds
# them only where it has them, so a folder made before they existed is still the same reproduction.
BEYOND_THE_PAPER = (
    "stress_scenarios",
    "stress_episodes",
    "perturbations",
    "robustness_methods",
    "robustness_episodes",
    "layouts",
    "perturb",
)

REPRODUCE_PRESETS = {
    "full": ReproduceConfig("full", episodes=100, sweep_episodes=100),
    "quick": ReproduceConfig("quick", episodes=20, sweep_episodes=10),
}
