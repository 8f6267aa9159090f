"""The networks of the paper (section VI-B): Diffuser's temporal U-Net, the value model that
shares its encoder, and the inverse-dynamics MLP; and ours: the goal-conditioned U-Net a
guided sampler is distilled into, and the forward-dynamics MLP.

Trajectories are tensors (batch, horizon, channels). The U-Net halves the horizon at every
level with a strided convolution (rounding up) and crops the upsampled features back to the
skip connection's length, so any horizon works, the paper's 20 and 40 included.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from safediff.config import DynamicsConfig, InverseDynamicsConfig, UNetConfig, ValueConfig


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        half = dim // 2
        self.register_buffer(
            "frequencies", torch.exp(-math.log(10_000) * torch.arange(half) / (half - 1)), persistent=False
        )

    def forward(self, steps: torch.Tensor) -> torch.Tensor:
        angles = steps.float()[:, None] * self.frequencies[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _time_mlp(width: int) -> nn.Sequential:
    """Diffusion step -> embedding: sinusoid, then a 2-layer MLP."""
    return nn.Sequential(
        SinusoidalEmbedding(width), nn.Linear(width, 4 * width), nn.Mish(), nn.Linear(4 * width, width)
    )


class ConvBlock(nn.Sequential):
    def __init__(self, channels_in: int, channels_out: int, kernel: int, groups: int):
        super().__init__(
            nn.Conv1d(channels_in, channels_out, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, channels_out),
            nn.Mish(),
        )


class ResidualBlock(nn.Module):
    """Two temporal convolutions; the time embedding is added after the first."""

    def __init__(self, channels_in: int, channels_out: int, time_dim: int, kernel: int, groups: int):
        super().__init__()
        self.first = ConvBlock(channels_in, channels_out, kernel, groups)
        self.second = ConvBlock(channels_out, channels_out, kernel, groups)
        self.time = nn.Sequential(nn.Mish(), nn.Linear(time_dim, channels_out))
        self.skip = nn.Conv1d(channels_in, channels_out, 1) if channels_in != channels_out else nn.Identity()

    def forward(self, x: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        return self.second(self.first(x) + self.time(time)[:, :, None]) + self.skip(x)


class Encoder(nn.Module):
    """The U-Net's down path: at each level two residual blocks, then halve the horizon."""

    def __init__(self, channels: int, config: UNetConfig):
        super().__init__()
        if config.width % config.groups:
            raise ValueError(f"U-Net width {config.width} must be a multiple of its {config.groups} norm groups")
        widths = [config.width * m for m in config.multipliers]
        self.widths = widths
        self.time = _time_mlp(config.width)
        self.levels = nn.ModuleList()
        previous = channels
        for level, width in enumerate(widths):
            last = level == len(widths) - 1
            self.levels.append(
                nn.ModuleList(
                    [
                        ResidualBlock(previous, width, config.width, config.kernel, config.groups),
                        ResidualBlock(width, width, config.width, config.kernel, config.groups),
                        nn.Identity() if last else nn.Conv1d(width, width, 3, stride=2, padding=1),
                    ]
                )
            )
            previous = width

    def forward(self, x: torch.Tensor, steps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        time = self.time(steps)
        skips = []
        for first, second, down in self.levels:
            x = second(first(x, time), time)
            skips.append(x)
            x = down(x)
        return x, time, skips


class TemporalUNet(nn.Module):
    """Predicts noise or the clean trajectory from a noisy trajectory and its diffusion step.
    `inputs`: channels read, where more than the `channels` predicted."""

    def __init__(self, channels: int, config: UNetConfig, inputs: int | None = None):
        super().__init__()
        self.encoder = Encoder(inputs or channels, config)
        widths, time_dim = self.encoder.widths, config.width
        block = lambda a, b: ResidualBlock(a, b, time_dim, config.kernel, config.groups)  # noqa: E731
        self.middle = nn.ModuleList([block(widths[-1], widths[-1]), block(widths[-1], widths[-1])])
        self.ups = nn.ModuleList()
        for level in reversed(range(1, len(widths))):
            wide, narrow = widths[level], widths[level - 1]
            self.ups.append(
                nn.ModuleList(
                    [
                        block(2 * wide, narrow),
                        block(narrow, narrow),
                        nn.ConvTranspose1d(narrow, narrow, 4, stride=2, padding=1),
                    ]
                )
            )
        self.head = nn.Sequential(
            ConvBlock(widths[0] * 2, widths[0], config.kernel, config.groups), nn.Conv1d(widths[0], channels, 1)
        )

    def forward(self, trajectory: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        x, time, skips = self.encoder(trajectory.transpose(1, 2), steps)
        for block in self.middle:
            x = block(x, time)
        for first, second, up in self.ups:
            x = torch.cat([x, skips.pop()], dim=1)
            x = up(second(first(x, time), time))
            x = x[..., : skips[-1].shape[-1]]
        x = torch.cat([x, skips.pop()], dim=1)
        return self.head(x).transpose(1, 2)


class GoalConditionedUNet(nn.Module):
    """The temporal U-Net with the goal as two extra input channels at every time step (as the
    value model reads it): what a value-guided sampler is distilled into, since the guidance it
    replaces is the goal's."""

    def __init__(self, channels: int, config: UNetConfig):
        super().__init__()
        self.unet = TemporalUNet(channels, config, inputs=channels + 2)

    def forward(self, trajectory: torch.Tensor, goal: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        goal_channels = goal[:, None, :].expand(-1, trajectory.shape[1], -1)
        return self.unet(torch.cat([trajectory, goal_channels], dim=-1), steps)

    @torch.no_grad()
    def start_from(self, unet: TemporalUNet) -> None:
        """The U-Net's weights, the goal read with zero weights: it starts as the U-Net itself."""
        own, given = self.unet.state_dict(), unet.state_dict()
        for name, weight in own.items():
            weight.zero_()
            if name not in given:  # a skip the U-Net's input did not need (as many channels as its width)
                if name.endswith("weight"):
                    weight[:, :, 0].copy_(torch.eye(*weight.shape[:2]))
            elif weight.shape == given[name].shape:
                weight.copy_(given[name])
            else:  # a layer that reads the input: the goal's channels come last
                weight[:, : given[name].shape[1]].copy_(given[name])


class ValueNetwork(nn.Module):
    """V(tau, g): the U-Net's encoder over the states with the goal as extra channels, then an MLP.

    The goal enters every time step, so the convolutions can compare positions with it directly.
    """

    def __init__(self, state_dim: int, horizon: int, config: ValueConfig):
        super().__init__()
        self.encoder = Encoder(state_dim + 2, config.encoder)
        length = horizon
        for _ in range(len(config.encoder.multipliers) - 1):
            length = (length + 1) // 2
        features = self.encoder.widths[-1] * length + config.encoder.width
        self.head = nn.Sequential(
            nn.Linear(features, config.hidden),
            nn.Mish(),
            nn.Linear(config.hidden, config.hidden),
            nn.Mish(),
            nn.Linear(config.hidden, 1),
        )

    def forward(self, states: torch.Tensor, goal: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        goal_channels = goal[:, None, :].expand(-1, states.shape[1], -1)
        x, time, _ = self.encoder(torch.cat([states, goal_channels], dim=-1).transpose(1, 2), steps)
        return self.head(torch.cat([x.flatten(1), time], dim=-1)).squeeze(-1)


class InverseDynamics(nn.Module):
    """a_t = h(s_t, s_t+1), in normalised units."""

    def __init__(self, state_dim: int, action_dim: int, config: InverseDynamicsConfig):
        super().__init__()
        self.net = _mlp(2 * state_dim, config.hidden, action_dim)

    def forward(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([state, next_state], dim=-1))


def _mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    layers, previous = [], inputs
    for width in hidden:
        layers += [nn.Linear(previous, width), nn.ReLU()]
        previous = width
    return nn.Sequential(*layers, nn.Linear(previous, outputs))


class ForwardDynamics(nn.Module):
    """s_t+1 = s_t + f(s_t, a_t), in normalised units: the change is what the network learns."""

    def __init__(self, state_dim: int, action_dim: int, config: DynamicsConfig):
        super().__init__()
        self.net = _mlp(state_dim + action_dim, config.hidden, state_dim)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return state + self.net(torch.cat([state, action], dim=-1))


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
