"""Training with several processes: what `torchrun` sets up, for `safediff.training.trainer`.

`torchrun --nproc_per_node N -m safediff train ...` starts N processes and tells each its
rank through the environment (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT).
Each joins one process group (NCCL with `--device cuda`, one GPU per process; gloo on the
CPU, the default), wraps its network in DistributedDataParallel, which averages the gradients
of every step over the processes, so N processes of batch B train as one process of batch
N x B. Without torchrun there is one process and nothing here does anything.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn

from safediff.devices import torch_device


@dataclass(frozen=True)
class Processes:
    """Where this process stands among those torchrun started (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @classmethod
    def from_environment(cls) -> Processes:
        try:
            return cls(*(int(os.environ.get(name, default)) for name, default in _VARIABLES))
        except ValueError:
            said = ", ".join(f"{name}={os.environ.get(name)!r}" for name, _ in _VARIABLES)
            raise ValueError(f"torchrun's variables must be integers, got {said}") from None

    @property
    def main(self) -> bool:
        """The process that evaluates, writes files and reports."""
        return self.rank == 0

    @property
    def several(self) -> bool:
        return self.world_size > 1

    def start(self, device: str = "cpu") -> torch.device:
        """Join the process group (if there are several processes); the device this process trains on:
        the CPU, or for `device` "cuda" the local rank's GPU (refused where torch finds none)."""
        cuda = torch_device(device).type == "cuda"
        if self.several and not dist.is_initialized():
            dist.init_process_group("nccl" if cuda else "gloo", rank=self.rank, world_size=self.world_size)
        if not cuda:
            return torch.device("cpu")
        torch.cuda.set_device(self.local_rank)
        return torch.device("cuda", self.local_rank)

    def stop(self) -> None:
        if self.several and dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()

    def wrap(self, network: nn.Module, device: torch.device) -> nn.Module:
        """The network whose backward pass averages gradients over the processes."""
        if not self.several:
            return network
        ids = [device.index] if device.type == "cuda" else None
        return nn.parallel.DistributedDataParallel(network, device_ids=ids)

    def mean(self, value: float) -> float:
        """`value` averaged over the processes."""
        if not self.several:
            return value
        device = torch.device("cuda", self.local_rank) if dist.get_backend() == "nccl" else torch.device("cpu")
        tensor = torch.tensor([value], dtype=torch.float64, device=device)
        dist.all_reduce(tensor)
        return float(tensor.item()) / self.world_size

    def gather(self, value: Any) -> list[Any]:
        """Every process's `value`, by rank."""
        if not self.several:
            return [value]
        values: list[Any] = [None] * self.world_size
        dist.all_gather_object(values, value)
        return values


_VARIABLES = (("RANK", "0"), ("WORLD_SIZE", "1"), ("LOCAL_RANK", "0"))
