"""Where the networks run: the CPU, the default and where every committed result was made, or a CUDA GPU.

Every entry point that takes `--device` (train, evaluate, reproduce, demo, the latency benchmark)
reads it through `torch_device`, so a machine without a GPU refuses `cuda` before any work, in
the same words everywhere. The oracle's MuJoCo physics and the episodes stay on the CPU.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

DEVICES = ("cpu", "cuda")
DEVICE_HELP = "where the networks run: cpu (default) or cuda, the GPU torch finds (under torchrun, the local rank's)"


def torch_device(name: str | torch.device) -> torch.device:
    """The torch device `name` ("cpu", "cuda" or "cuda:N") names, refused where torch cannot run on it."""
    import torch  # here: the command line's --help imports this module, and torch takes seconds to import

    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"unknown device {str(name)!r}; valid devices: {list(DEVICES)}") from None
    if device.type not in DEVICES:
        raise ValueError(f"unknown device {str(name)!r}; valid devices: {list(DEVICES)}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"--device {name}: torch finds no CUDA GPU here (torch {torch.__version__}, "
                "torch.cuda.is_available() is False); install a CUDA build of torch on a machine with a GPU, or "
                "leave --device at cpu"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"--device {name}: torch finds {torch.cuda.device_count()} CUDA GPUs here, numbered from 0"
            )
    return device


def describe(device: torch.device) -> str:
    """The device as a results file records it: with the GPU's name on a GPU."""
    if device.type != "cuda":
        return str(device)
    import torch

    return f"{device} ({torch.cuda.get_device_name(device)})"
