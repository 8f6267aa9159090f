"""The demo checks the models of every robot it shows before it runs an episode of any."""

import pytest

from helpers import _no_work
from safediff.planning import PlannerConfig

CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False)  # untraced: tracing costs more than these short episodes


def test_demo_checks_every_robots_models_before_running_any(smoke_models, tmp_path, monkeypatch):
    _no_work(monkeypatch, "safediff.evaluation.demo", "run_episodes")
    root = tmp_path / "checkpoints"
    root.mkdir()
    (root / "point_mass").symlink_to(smoke_models["states"].diffusion_path.parent)
    (root / "quadrotor2d").mkdir(parents=True)
    for name in ("diffusion-states.pt", "value.pt", "inverse-dynamics.pt", "dynamics.pt"):
        (root / "quadrotor2d" / name).write_bytes(b"damaged")
    from safediff.evaluation.config import DemoConfig
    from safediff.evaluation.demo import demo

    with pytest.raises(ValueError, match="quadrotor2d/diffusion-states.pt cannot be read"):
        demo(DemoConfig(episodes=1, robots=("point_mass", "quadrotor2d")), tmp_path / "videos", root, CONFIG)
