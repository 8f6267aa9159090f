"""How long the command line takes to answer: `safediff --help`, every subcommand's `--help`, `--version`
and argument errors, each the best of a few fresh interpreters, against a budget of 1 s and against
bare Python and `import torch` measured the same way.

    python benchmarks/cli_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

from safediff.cli import COMMANDS

BUDGET = 1.0  # s: the command line's answer to help, a typo or --version (issue 32)


def best_of(command: list[str], repeats: int) -> float:
    """The shortest wall time of `command` in `repeats` runs: the machine's noise only ever adds."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(command, capture_output=True, check=False)
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    python = [sys.executable]
    calls = {
        "python -c pass": [*python, "-c", "pass"],
        "python -c 'import torch'": [*python, "-c", "import torch"],
        "safediff --help": [*python, "-m", "safediff", "--help"],
        "safediff --version": [*python, "-m", "safediff", "--version"],
        "safediff evaluat (a typo)": [*python, "-m", "safediff", "evaluat"],
        **{f"safediff {name} --help": [*python, "-m", "safediff", name, "--help"] for name in COMMANDS},
        "safediff evaluate --robot (no value)": [*python, "-m", "safediff", "evaluate", "--robot"],
    }
    print(f"{'call':<40} {'best s':>7} {'of budget':>10}")
    for label, command in calls.items():
        seconds = best_of(command, args.repeats)
        print(f"{label:<40} {seconds:7.3f} {seconds / BUDGET:9.2f}x")


if __name__ == "__main__":
    main()
