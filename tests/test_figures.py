"""The figures show the Wilson interval of each success rate they draw: error bars on Fig. 2, printed
intervals on Fig. 1."""

from dataclasses import replace

import numpy as np
import pytest
from matplotlib.container import BarContainer

from safediff.reproduce import plots
from safediff.reproduce.config import ReproduceConfig
from safediff.reproduce.tables import wilson


class _Cells:
    """A reproduction whose cells are made up: success `rate` of `episodes`, whatever the request."""

    def __init__(self, rate: float, episodes: int):
        self.cell = {"success_rate": rate, "episodes": episodes, "collisions": 3, "mean_timesteps": 30.0}

    def cells(self, requests: list) -> list[dict]:
        return [dict(self.cell) for _ in requests]


@pytest.fixture
def drawn(monkeypatch) -> list:
    """The figures a figure function saves, kept open to read back."""
    figures: list = []
    monkeypatch.setattr(plots.figures, "save", lambda figure, path: figures.append(figure) or path)
    yield figures
    for figure in figures:
        plots.figures.pyplot().close(figure)


CONFIG = ReproduceConfig("test", episodes=20, sweep_episodes=20, robots=("point_mass",), scales=(1, 10))


def test_figure_2_has_the_wilson_interval_of_each_success_rate_as_error_bars(drawn, tmp_path):
    plots.figure_2(_Cells(0.85, 20), CONFIG, tmp_path / "fig2.png")
    collisions, success = drawn[0].axes[:2]
    low, high = wilson(17, 20)
    bars = [c for c in success.containers if isinstance(c, BarContainer)]
    assert len(bars) == 2  # Diffuser, projection
    for method in bars:
        segments = method.errorbar.lines[2][0].get_segments()
        np.testing.assert_allclose([(s[0][1], s[1][1]) for s in segments], [(low, high)] * 2)  # static, dynamic
    assert all(c.errorbar is None for c in collisions.containers if isinstance(c, BarContainer))


def test_figure_1_gives_every_success_rate_its_wilson_interval(drawn, tmp_path):
    plots.figure_1(_Cells(0.85, 20), replace(CONFIG, sweep_robots=("point_mass",)), tmp_path / "fig1.png")
    texts = [text.get_text() for text in drawn[0].axes[0].texts]
    low, high = wilson(17, 20)
    assert texts.count(f"[{low:.2f}, {high:.2f}]") == len(CONFIG.scales) * len(CONFIG.batches)
