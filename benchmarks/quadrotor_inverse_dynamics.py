"""Diagnostic for issue 10: is the quadrotor's learned inverse dynamics what makes w/ ID slow?

Runs the default planner (projection, w/ ID) on development seeds with the learned inverse
dynamics, or with eq. 22 inverted exactly (a test instrument the planner never uses: the thrust
difference from the change of pitch rate, the total thrust from the change of velocity against
the body axis integrated over the step), and prints success, mean timesteps and the tracking
error. With the exact inverse it also prints how far each sampled plan's first step is from
being one the robot can take: the share of first transitions that need an action outside the
action set, and the median gap between the first position step and the step its velocities
imply.

    python benchmarks/quadrotor_inverse_dynamics.py --inverse exact --episodes 20
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from envs import quadrotor2d
from safediff.models.checkpoint import Models
from safediff.evaluation.episodes import run_episodes, summarise
from safediff.paths import robot_checkpoints
from safediff.planning import PlannerConfig, selection


class ExactInverse(torch.nn.Module):
    """Eq. 22 inverted over one control step, in the checkpoint's normalised units; records how
    feasible the asked transitions are."""

    def __init__(self, models: Models, quadrature: int = 40):
        super().__init__()
        self.models, self.normaliser = models, models.inverse_dynamics.normaliser
        self.dt = models.robot.control_timestep
        self.fractions = (torch.arange(quadrature, dtype=torch.float64) + 0.5) / quadrature
        self.outside: list[float] = []
        self.gaps: list[float] = []

    def forward(self, state: torch.Tensor, following: torch.Tensor) -> torch.Tensor:
        s, n = (self.normaliser.unnormalise(v.double(), "state") for v in (state, following))
        dt, q = self.dt, quadrotor2d
        difference = q.INERTIA * (n[..., 6] - s[..., 6]) / (q.ARM * dt)
        t = self.fractions * dt
        pitch = (
            torch.atan2(s[..., 4], s[..., 5])[..., None]
            + s[..., 6, None] * t
            + 0.5 * (difference * q.ARM / q.INERTIA)[..., None] * t**2
        )
        axis = (
            torch.stack([-torch.sin(pitch).mean(-1), torch.cos(pitch).mean(-1)], dim=-1) * dt
        )  # the body axis integrated over the step
        change = torch.stack([n[..., 1] - s[..., 1], n[..., 3] - s[..., 3] + q.GRAVITY * dt], dim=-1)
        total = q.MASS * (change * axis).sum(-1) / (axis * axis).sum(-1)
        actions = torch.stack([(total + difference) / 2, (total - difference) / 2], dim=-1)
        self.outside.append(float((~self.models.robot.actions.contains(actions.numpy(), tolerance=0.0)).mean()))
        implied = torch.stack([s[..., 1] + n[..., 1], s[..., 3] + n[..., 3]], dim=-1) * dt / 2
        self.gaps.append(
            float((torch.stack([n[..., 0] - s[..., 0], n[..., 2] - s[..., 2]], dim=-1) - implied).norm(dim=-1).median())
        )
        return self.normaliser.normalise(actions, "action").float()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--inverse", choices=("learned", "exact"), default="exact")
    parser.add_argument("--scenario", default="empty")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument(
        "--seed", type=int, default=100, help="first seed (default: development seeds, not the 0-99 of the results)"
    )
    args = parser.parse_args()
    models = Models.load(robot_checkpoints("quadrotor2d"), "quadrotor2d", "states")
    exact = ExactInverse(models)
    if args.inverse == "exact":
        # The planner decodes its first action through `selection.FirstAction`; hand it the instrument instead.
        original = selection.FirstAction.__init__
        selection.FirstAction.__init__ = lambda self, robot, inverse, normaliser: original(
            self, robot, exact, normaliser
        )
    results = run_episodes(models, args.scenario, PlannerConfig(), args.episodes, seed=args.seed, progress=True)
    summary = summarise(results, models.robot.episode_steps)
    print(
        f"{args.inverse} inverse dynamics, {args.scenario}, seeds {args.seed}-{args.seed + args.episodes - 1}: success "
        f"{summary['success_rate']:.2f}, "
        f"mean timesteps {summary['mean_timesteps']:.1f}, timeouts {summary['timeouts']}, tracking error median "
        f"{summary['tracking_error_m']['median'] * 1e3:.1f} mm"
    )
    if args.inverse == "exact":
        print(
            f"sampled plans whose first transition needs an action outside the set: {np.mean(exact.outside):.1%}; "
            "median gap between a plan's first position step and its velocities' step: "
            f"{np.median(exact.gaps) * 1e3:.1f} mm"
        )


if __name__ == "__main__":
    main()
