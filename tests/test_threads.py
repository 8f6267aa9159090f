"""One torch thread per process by default (safediff.threads), the user's choice respected, and the
count recorded with every result."""

import os
import subprocess
import sys

import pytest

from safediff.evaluation.episodes import evaluate
from safediff.planning import PlannerConfig

pytestmark = pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2, reason="on one CPU torch starts with one thread anyway: nothing to tell apart"
)

CHILD = "import subprocess, sys; print(subprocess.check_output([sys.executable, '-c', {!r}], text=True).strip())"
THREADS = "import torch; print(torch.get_num_threads())"


def _threads(code: str, **variables: str) -> int:
    """torch's thread count printed by `code` in a fresh interpreter, with no OMP_NUM_THREADS unless given."""
    environment = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"} | variables
    return int(subprocess.check_output([sys.executable, "-c", code], env=environment, text=True).strip())


@pytest.mark.parametrize(
    "code",
    [
        f"import safediff; {THREADS}",
        f"import torch; import safediff; {THREADS}",  # torch first: set directly
        "import safediff.cli; import torch; print(torch.get_num_threads())",  # the command line
        "import safediff; " + CHILD.format(THREADS),  # processes it starts (Ray workers, torchrun ranks)
    ],
)
def test_one_thread_by_default(code):
    assert _threads(THREADS) >= 2  # torch's own default here, for contrast
    assert _threads(code) == 1


def test_the_users_choice_wins():
    assert _threads(f"import safediff; {THREADS}", OMP_NUM_THREADS="2") == 2
    assert _threads("import safediff, torch; torch.set_num_threads(2); print(torch.get_num_threads())") == 2


def test_a_summary_records_the_thread_count_it_was_computed_with(smoke_models):
    import torch

    summary = evaluate(smoke_models["states"], "empty", PlannerConfig(method="diffuser", batch=2), 1, max_steps=2)
    assert summary["torch_threads"] == torch.get_num_threads()
