"""Open-loop rollouts of one episode's own compiled model, many at once, with its true obstacle schedule.

`Rollouts` copies an episode's MuJoCo model after its reset (the obstacles' sizes are the
episode's) and runs N action sequences from a snapshot through `mujoco.rollout`: each action
is projected onto the robot's action set and held for a control step's physics substeps, as
`NavigationTask` and `NavigationPhysics` do, so a rollout is the episode's own future under
those actions. The copy is the nominal robot's (`NavigationPhysics.nominal_model`): a
`Perturbation` of the simulated robot's mass, gains or damping stays unseen, and a rollout
then is what the nominal robot would do; a task's delay and observation noise it never sees
(it starts from the physics' true state). Obstacles are handled one of two ways (`OBSTACLES`):

- "tracked": their mocap bodies follow `ObstacleSchedule.positions` at every substep, and they
  collide as in the episode: a rollout equals stepping the environment bit for bit, contacts
  included;
- "ignored": the copy has no obstacle to touch (every geom on a mocap body disarmed), which is
  cheaper (benchmarks/oracle_speed.py); a rollout equals stepping the environment until the
  robot touches an obstacle, which a planner knowing the schedule avoids anyway.

Only the physics' public interface is read (model, nominal_model, data, snapshot, schedule, robot, state_map),
never its slots' names, so the rollouts hold for any arena the scene builds.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from envs.navigation import SNAPSHOT, NavigationPhysics

OBSTACLES = ("tracked", "ignored")
_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_TRACKED_CONTROL = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS)


@dataclass
class Paths:
    """What N rollouts of H control steps went through, start included."""

    states: np.ndarray  # (N, H+1, S) the robot's states at the control steps
    positions: np.ndarray  # (N, H*substeps+1, 2) its planar positions at every physics substep
    times: np.ndarray  # (H*substeps+1,) the episode's time at each of them, s


class Rollouts:
    """Rollouts of `physics`' episode as it is now (copied: stepping them leaves the episode alone).

    `threads`: how many threads of MuJoCo's (persistent, shared) rollout pool run them; 0 or 1: the calling thread."""

    def __init__(self, physics: NavigationPhysics, threads: int = 0, obstacles: str = "ignored"):
        if obstacles not in OBSTACLES:
            raise ValueError(f"obstacles must be one of {OBSTACLES}, got {obstacles!r}")
        if not (isinstance(threads, (int, np.integer)) and threads >= 0):
            raise ValueError(f"threads must be a whole number >= 0 (0: the calling thread), got {threads!r}")
        model = physics.nominal_model()
        self.robot, self.state_map, self.schedule = physics.robot, physics.state_map, physics.schedule
        self.obstacles = obstacles
        steps = self.robot.control_timestep / model.opt.timestep
        self.substeps = int(round(steps))
        if self.substeps < 1 or abs(steps - self.substeps) > 1e-6:
            raise ValueError(
                f"robot {self.robot.name!r}: the control timestep {self.robot.control_timestep} s is not a whole "
                f"number of physics timesteps ({model.opt.timestep} s)"
            )
        on_mocap = model.body_mocapid[model.geom_bodyid] >= 0
        if obstacles == "ignored":
            model.geom_contype[on_mocap] = 0
            model.geom_conaffinity[on_mocap] = 0
            mocap_bodies = model.body_mocapid >= 0
            model.body_contype[mocap_bodies] = 0
            model.body_conaffinity[mocap_bodies] = 0
            if not _can_touch(model):  # the same physics, without a collision pass that finds nothing
                model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        else:
            self._moving = np.flatnonzero(self.schedule.moving)
            self._mocaps = self._obstacle_mocaps(physics, on_mocap)[self._moving]
        self._plane = list(self.robot.plane)
        self._model = model
        self._datas = [mujoco.MjData(model) for _ in range(max(threads, 1))]
        self._qpos = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        self._qvel = self._qpos + model.nq

    def _obstacle_mocaps(self, physics: NavigationPhysics, on_mocap: np.ndarray) -> np.ndarray:
        """The mocap body carrying each of the schedule's obstacles: those of the geoms that can
        touch something, matched by where they are now to where the schedule puts each obstacle."""
        model, data = physics.model.ptr, physics.data.ptr
        armed = on_mocap & ((model.geom_contype != 0) | (model.geom_conaffinity != 0))
        mocaps = np.unique(model.body_mocapid[model.geom_bodyid[armed]])
        expected = self.schedule.positions(data.time)
        gap = np.abs(data.mocap_pos[mocaps][None, :, self.robot.plane] - expected[:, None]).max(axis=-1)
        match = gap.argmin(axis=1) if len(mocaps) else np.zeros(len(expected), dtype=int)
        if (
            len(mocaps) != len(expected)
            or np.any(gap[np.arange(len(expected)), match] > 1e-9)
            or len(set(match.tolist())) != len(match)
        ):
            raise ValueError(
                f"the physics has {len(mocaps)} armed obstacle bodies for a schedule of {len(expected)} obstacles, "
                "not one at each obstacle's place: build the rollouts after the episode's reset (set_obstacles), "
                "or use obstacles='ignored'"
            )
        return mocaps[match]

    def run(self, snapshot: np.ndarray, actions: np.ndarray, warmstart: np.ndarray | None = None) -> Paths:
        """Roll `actions` (N, H, A), one per control step, out from `snapshot`
        (`NavigationPhysics.snapshot()` of this episode); `warmstart`: the physics' `qacc_warmstart`
        then, for a solver with constraints to start where the episode's would."""
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 3 or actions.shape[-1] != self.robot.action_dim:
            raise ValueError(
                f"actions must have shape (N, H, {self.robot.action_dim}) (rollouts, control steps, action), got "
                f"{actions.shape}"
            )
        model, data = self._model, self._datas[0]
        mujoco.mj_setState(model, data, np.asarray(snapshot, dtype=np.float64), SNAPSHOT)
        start = np.empty(mujoco.mj_stateSize(model, _FULLPHYSICS))
        mujoco.mj_getState(model, data, start, _FULLPHYSICS)
        count = len(actions)
        controls = np.repeat(self.robot.actions.project(actions), self.substeps, axis=1)
        if self.obstacles == "tracked":
            controls, spec = self._with_obstacles(controls, data), _TRACKED_CONTROL
        else:
            spec = int(mujoco.mjtState.mjSTATE_CTRL)
        initial = None if warmstart is None else np.asarray(warmstart, dtype=np.float64)[None]
        states, _ = mujoco.rollout.rollout(
            [model] * count,
            self._datas,
            start[None],
            controls,
            control_spec=spec,
            initial_warmstart=initial,
            persistent_pool=True,
        )
        states = np.concatenate([np.broadcast_to(start, (count, 1, len(start))), states], axis=1)
        qpos, qvel = states[..., self._qpos : self._qvel], states[..., self._qvel : self._qvel + model.nv]
        robot = self.state_map.state(qpos, qvel)
        times = states[0, :, 0]
        return Paths(robot[:, :: self.substeps], robot[..., list(self.robot.position_indices)], times)

    def _with_obstacles(self, controls: np.ndarray, data: mujoco.MjData) -> np.ndarray:
        """Controls with every mocap body's position appended, the moving obstacles' from the
        schedule at each substep's start, timed as `NavigationPhysics.step` times them."""
        count, steps = controls.shape[:2]
        timestep = self._model.opt.timestep
        # The time at each control step's start, added up one timestep at a time as mj_step adds it
        # (numpy's cumsum adds in order, so the sums are the episode's own to the last bit).
        clock = np.cumsum(np.concatenate([[data.time], np.full(steps, timestep)]))
        times = clock[: steps : self.substeps, None] + timestep * np.arange(self.substeps)
        mocap = np.broadcast_to(data.mocap_pos, (steps,) + data.mocap_pos.shape).copy()
        mocap[:, self._mocaps[:, None], self._plane] = self.schedule.positions(times.reshape(-1))[:, self._moving]
        return np.concatenate(
            [controls, np.broadcast_to(mocap.reshape(1, steps, -1), (count, steps, mocap[0].size))], axis=-1
        )


def _can_touch(model: mujoco.MjModel) -> bool:
    """Whether any two geoms of different bodies may collide (by their collision bits, or an explicit pair)."""
    bits = (model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0
    other_body = model.geom_bodyid[:, None] != model.geom_bodyid[None, :]
    return model.npair > 0 or bool((bits & other_body).any())
