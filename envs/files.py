"""Writing a file so that a crash never leaves half of it: the one atomic-write helper of safediff."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Callable


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """`write(temporary)` fills a hidden file beside `path` (same suffix, for writers that choose
    the format by it), which is then renamed over `path`; on failure nothing is left behind. The
    temporary file is this writer's own, so processes writing one path at once (two reproduce
    runs into one folder) each replace it whole, never with a file the other is still writing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}{path.suffix}")
    try:
        write(partial)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path
