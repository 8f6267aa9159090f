"""The Gymnasium ids' flat observation and its way back to the task's observation dictionary.

A task's observation is a dictionary of arrays, in this order: `state` (the robot's state, spec
order), `goal` (2), then one row per obstacle slot of `obstacle_position` (2), `obstacle_velocity`
(2), `obstacle_size` (2: radius twice, or box half sizes), `obstacle_is_box` and `obstacle_mask`
(whether the slot holds an obstacle). The flat observation is these arrays raveled and
concatenated. The number of slots is the scene's (16 by default; more for a layout with more
obstacles), so `unflatten_observation` reads it from the flat observation's size.
"""

from __future__ import annotations

import functools
from typing import Mapping, NamedTuple

import numpy as np

from envs.registry import load
from envs.robot import RobotSpec


def flatten_observation(observation: Mapping[str, np.ndarray]) -> np.ndarray:
    """The flat Gymnasium observation (float64) of a task's observation dictionary."""
    return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in observation.values()])


def unflatten_observation(robot: str | RobotSpec, flat) -> dict[str, np.ndarray]:
    """The task's observation dictionary of `robot` from a flat Gymnasium observation: the inverse
    of `flatten_observation`. `flat` is one observation (size,), or a batch (N, size), which gives
    every array a leading axis N. A size that fits no number of obstacle slots is a ValueError."""
    name = robot.name if isinstance(robot, RobotSpec) else robot
    flat = np.asarray(flat, dtype=np.float64)
    layout = _layout(name)
    if flat.ndim not in (1, 2):
        raise ValueError(
            f"a flat observation of robot {name!r} is one observation (size,) or a batch (N, size), got shape "
            f"{flat.shape}"
        )
    slots, remainder = divmod(flat.shape[-1] - layout.fixed_size, layout.slot_size)
    if remainder or slots < 0:
        parts = {
            slotted: ", ".join(
                f"{key} {int(np.prod(shape))}" for key, shape, per_slot in layout.arrays if per_slot == slotted
            )
            for slotted in (False, True)
        }
        raise ValueError(
            f"a flat observation of robot {name!r} has {layout.fixed_size} entries ({parts[False]}) plus "
            f"{layout.slot_size} per obstacle slot ({parts[True]}): "
            f"{layout.fixed_size + layout.slot_size * layout.default_slots} with the scene's default "
            f"{layout.default_slots} slots; got {flat.shape[-1]} (shape {flat.shape}). Pass an observation of one of "
            "the robot's Gymnasium environments, or the task's observation dictionary"
        )
    observation, start = {}, 0
    for key, shape, per_slot in layout.arrays:
        shape = (slots, *shape) if per_slot else shape
        size = int(np.prod(shape))
        observation[key] = flat[..., start : start + size].reshape(flat.shape[:-1] + shape).copy()
        start += size
    return observation


class _Layout(NamedTuple):
    arrays: tuple[tuple[str, tuple[int, ...], bool], ...]  # (key, shape, per slot) in order; one slot's shape
    fixed_size: int  # entries of the arrays that are not per slot
    slot_size: int  # entries per obstacle slot
    default_slots: int


@functools.cache
def _layout(robot: str) -> _Layout:
    """The arrays of `robot`'s observation, read from its task's observation spec."""
    env = load(robot, "empty")
    per_slot, pool = set(env.physics.obstacle_observation()), env.physics.pool
    arrays = tuple(
        (key, spec.shape[1:] if key in per_slot else spec.shape, key in per_slot)
        for key, spec in env.observation_spec().items()
    )
    sizes = [(int(np.prod(shape)), slotted) for _, shape, slotted in arrays]
    return _Layout(
        arrays,
        sum(size for size, slotted in sizes if not slotted),
        sum(size for size, slotted in sizes if slotted),
        pool.boxes + pool.circles,
    )
