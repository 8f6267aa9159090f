"""Wall time per named stage of a control step, with one helper instead of clock pairs in the logic."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

import torch


class StageTimer:
    """`with timer("denoise"): ...` adds the block's seconds to `timer.seconds["denoise"]`. On a GPU
    each block waits for the kernels it launched, so that a stage's time is its own and not the next
    stage's that happens to wait for them."""

    def __init__(self, device: torch.device = torch.device("cpu")) -> None:
        self.seconds: dict[str, float] = {}
        self.gpu = device if device.type == "cuda" else None

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            if self.gpu is not None:
                torch.cuda.synchronize(self.gpu)
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - start
