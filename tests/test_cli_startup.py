"""The command line answers at once: its help, its version and its argument errors import none of the
libraries that take seconds (torch, mediapy, matplotlib, dm_control); the top level imports not even
the benchmark. Timed in docs/speed.md, "The command line"; here only what is imported is asserted."""

import json
import subprocess
import sys

from safediff.cli import COMMANDS

SLOW = ("torch", "mediapy", "matplotlib", "dm_control")
CALLS = [
    ["--help"],
    ["--version"],
    ["evaluat"],
    *([command, "--help"] for command in COMMANDS),
    ["evaluate", "--robot"],
]
# Each call in turn in one fresh interpreter, the libraries imported so far after each.
PROGRAM = f"""
import contextlib, io, json, sys
from safediff.cli import main
imported = []
for argv in {CALLS!r}:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            main(argv)
        except SystemExit:
            pass
    imported.append(sorted(name for name in {SLOW + ("envs", "mujoco")!r} if name in sys.modules))
print(json.dumps(imported))
"""


def test_help_version_and_argument_errors_import_no_slow_library():
    result = subprocess.run([sys.executable, "-c", PROGRAM], capture_output=True, text=True, timeout=120, check=True)
    imported = dict(zip(map(" ".join, CALLS), json.loads(result.stdout)))
    for call, names in imported.items():
        assert not set(names) & set(SLOW), f"safediff {call} imported {names}"
    for call in ("--help", "--version", "evaluat"):  # the top level reads no registry
        assert imported[call] == [], f"safediff {call} imported {imported[call]}"
