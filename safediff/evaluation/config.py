"""The demo's settings (`safediff demo`), apart from the demo itself so that the command line reads
them without importing torch."""

from __future__ import annotations

from dataclasses import dataclass

from safediff.config import PAPER_ROBOTS
from safediff.planning.methods import get_method

DEMO_SCENARIO = "dynamic"
DEMO_METHODS = ("feasible", "projection", "diffuser")  # left to right in the video; the first is the safest


@dataclass(frozen=True)
class DemoConfig:
    episodes: int = 10  # seeds per round, evaluated together
    search: int = 30  # the most seeds per robot tried for one on which the methods end differently
    seed: int = 0  # the first seed
    robots: tuple[str, ...] = PAPER_ROBOTS
    methods: tuple[str, ...] = DEMO_METHODS
    max_steps: int | None = None  # shorter episodes than the robot's limit (tests); None: the protocol's
    width: int = 480  # of each panel
    height: int = 360
    gif: bool = True  # a half-size GIF beside the MP4, for a README

    def check(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {self.episodes}")
        if self.search < self.episodes:
            raise ValueError(f"search must be at least episodes ({self.episodes}), got {self.search}")
        if len(self.methods) < 2 or len(set(self.methods)) < len(self.methods):
            raise ValueError(f"the demo compares two or more different methods, got {list(self.methods)}")
        for method in self.methods:
            get_method(method)  # an unknown one is refused with the registered ones
