"""The one matplotlib setup: headless (Agg) pyplot, and figures saved atomically."""

from __future__ import annotations

from pathlib import Path

from envs.files import write_atomically


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot


def save(figure, path: str | Path, dpi: int = 100) -> Path:
    figure.tight_layout()
    written = write_atomically(path, lambda partial: figure.savefig(partial, dpi=dpi))
    pyplot().close(figure)
    return written
