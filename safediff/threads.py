"""One torch thread per process unless the user chose otherwise.

At these network sizes a second thread buys little on a quiet machine and costs several times
over on a busy one, where the threads of one process wait for each other behind another job
(docs/lab-notes.md, "Threads"). So `import safediff` makes torch use one thread, unless
`OMP_NUM_THREADS` is set (torch reads it at start); `torch.set_num_threads(n)` called after
importing safediff wins as usual. The count a result was computed with is recorded with it
(`torch_threads` in a summary), because torch's last bits depend on it.
"""

from __future__ import annotations

import os
import sys

DEFAULT_THREADS = 1
VARIABLE = "OMP_NUM_THREADS"


def apply_default() -> None:
    """One thread, unless `OMP_NUM_THREADS` chose: through the variable if torch has not started yet
    (its OpenMP runtime then starts with one thread, as do processes this one starts), else directly."""
    if VARIABLE in os.environ:
        return
    if "torch" not in sys.modules:
        os.environ[VARIABLE] = str(DEFAULT_THREADS)
        return
    import torch

    torch.set_num_threads(DEFAULT_THREADS)
