"""An artificial potential field: a classical planner for safediff, written outside the package.

The field asks for a velocity: toward the goal (proportional to the distance, saturating at a cruise
speed), away from each obstacle within an influence distance of its surface (Khatib's push
1/d - 1/d0, along the surface's normal as `envs.obstacles.shape_distance` measures it for the true
circle or box), with a share of that push turned along the surface, around the obstacle on the robot's
side of the line from its centre to the goal (so that an obstacle straight ahead is passed rather than
stopped at), and away from the arena's walls. Each obstacle pushes from where it comes closest to the
robot over a short look-ahead, both going on at their current velocities: a moving one from where it
is about to be, a static one before the robot's own motion brings it there. A velocity loop turns
the asked-for velocity into a desired planar acceleration, and the robot's drive turns that into
actions:

- point_mass: motors along the plane's axes push with mass times the acceleration (a PD on position
  and velocity toward the field's velocity);
- quadrotor2d: a cascade: the acceleration plus gravity gives the thrust vector, hence the total
  thrust (along the current body axis) and a desired pitch (limited); a PD on the pitch gives the
  torque, and the two rotors' thrusts are solved from total thrust and torque.

Masses, the pitch inertia, the rotors' lever arms and gravity are read from the robot's MJCF through
mujoco; every action is projected onto the robot's action set. Like any potential field it is
myopic: it gets stuck in local minima (a goal behind a wall, a gap it is pushed away from) and is
caught by fast obstacles it sees too late.

It implements the planner protocol of `safediff.planning.outside`: `reset(robot, seeds)`, then
`act(observations, episodes)` on the running episodes, with `plans` (each episode's current
position and the one its action is predicted to reach at the next control step). Installed
(`pip install --no-deps -e examples/potential_field`) it is `--method potential_field`, through the
`safediff.methods` entry point; without installing, `--method safediff_potential_field:planner`
from this folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import mujoco
import numpy as np

import envs
from envs.obstacles import shape_distance

LOOKAHEAD_SAMPLES = 6  # times, from now to the look-ahead, at which each obstacle's approach is checked
NORMAL_STEP = 1e-5  # m: the central difference that gives a shape's surface normal
FLOOR = 1e-3  # m: the smallest clearance the push is computed at (it is largest, not infinite, at contact)
OBSERVATION_KEYS = (
    "state",
    "goal",
    "obstacle_position",
    "obstacle_velocity",
    "obstacle_size",
    "obstacle_is_box",
    "obstacle_mask",
)


@dataclass(frozen=True)
class Gains:
    """One robot's field and velocity loop (tuned on development seeds 1000-1049, README.md)."""

    speed: float  # m/s: the fastest velocity the field asks for
    attraction: float  # 1/s: velocity asked toward the goal per metre of distance, below `speed`
    repulsion: float  # m^2/s: an obstacle's push at clearance d is repulsion * (1/d - 1/influence)
    influence: float  # m: clearance (robot's body to the obstacle's surface) beyond which it does not push
    swirl: float  # the share of the push turned along the surface, around the obstacle toward the goal
    lookahead: float  # s: how far ahead the robot's and each obstacle's approach is followed
    response: float  # s: the velocity loop's time constant, acceleration = (asked - velocity) / response
    tilt: float = 0.0  # rad: the largest pitch the quadrotor is asked for
    pitch_frequency: float = 0.0  # rad/s: natural frequency of the quadrotor's pitch PD (critically damped)


GAINS: dict[str, Gains] = {
    "point_mass": Gains(
        speed=2.0, attraction=1.5, repulsion=0.3, influence=0.8, swirl=1.0, lookahead=0.6, response=0.3
    ),
    "quadrotor2d": Gains(
        speed=2.0,
        attraction=1.0,
        repulsion=0.3,
        influence=1.0,
        swirl=1.0,
        lookahead=1.2,
        response=0.5,
        tilt=0.5,
        pitch_frequency=8.0,
    ),
}


class PotentialField:
    """The potential-field planner, batched over episodes and obstacles (safediff's planner protocol)."""

    name = "potential_field"  # the method's name in results, also as --method safediff_potential_field:planner

    def __init__(self, gains: Mapping[str, Gains] = GAINS):
        self.gains = dict(gains)
        self.plans: np.ndarray | None = None
        self._robot: envs.RobotSpec | None = None

    def reset(self, robot: envs.RobotSpec, seeds: Sequence[int]) -> None:
        """The field is memoryless: a reset only sets up the robot's drive from its spec and MJCF."""
        if robot.name not in DRIVES:
            raise ValueError(
                f"the potential field drives only the robots {sorted(DRIVES)} (it needs to know how each one's "
                f"actions move it), not {robot.name!r}; evaluate it with --robot point_mass or --robot quadrotor2d"
            )
        if robot.name not in self.gains:
            raise ValueError(f"no gains for robot {robot.name!r}; give PotentialField(gains=...) an entry for it")
        self._robot, self._gain = robot, self.gains[robot.name]
        self._drive = DRIVES[robot.name](robot, self._gain)
        self._episodes = len(seeds)
        self.plans = None

    def act(self, observations: Sequence[Mapping[str, np.ndarray]], episodes: Sequence[int]) -> np.ndarray:
        """Actions (len(episodes), action_dim) for the running episodes' observations, in order."""
        robot = self._robot
        if robot is None:
            raise RuntimeError("PotentialField.act before reset: call reset(robot, seeds) first")
        if len(observations) != len(episodes) or not len(episodes):
            raise ValueError(
                f"act needs one observation per running episode, got {len(observations)} for episodes {list(episodes)}"
            )
        if min(episodes) < 0 or max(episodes) >= self._episodes:
            raise ValueError(f"episodes must index the {self._episodes} seeds given to reset, got {list(episodes)}")
        seen = {key: np.stack([np.asarray(o[key], dtype=np.float64) for o in observations]) for key in OBSERVATION_KEYS}
        state = seen["state"]
        position, velocity = state[:, list(robot.position_indices)], state[:, list(robot.velocity_indices)]
        asked = self.velocity(position, velocity, seen)
        actions, acceleration = self._drive(state, (asked - velocity) / self._gain.response)
        dt = robot.control_timestep
        self.plans = np.stack([position, position + velocity * dt + acceleration * dt**2 / 2], axis=1)
        return actions

    def velocity(self, position: np.ndarray, velocity: np.ndarray, seen: Mapping[str, np.ndarray]) -> np.ndarray:
        """The velocity (E, 2) the field asks for at each episode's position."""
        gain, robot = self._gain, self._robot
        to_goal = seen["goal"] - position
        distance = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        asked = to_goal * np.minimum(gain.attraction, gain.speed / np.maximum(distance, FLOOR))
        times = np.linspace(0.0, gain.lookahead, LOOKAHEAD_SAMPLES)[:, None]
        closing = velocity[:, None] - seen["obstacle_velocity"]  # (E, S, 2) the robot's velocity relative to each
        offsets = (position[:, None] - seen["obstacle_position"])[:, :, None] + closing[:, :, None] * times  # (E,S,K,2)
        sizes, boxes = seen["obstacle_size"][:, :, None], seen["obstacle_is_box"][:, :, None] > 0.5
        clearances = shape_distance(offsets, sizes, boxes) - robot.radius
        clearances = np.where(seen["obstacle_mask"][:, :, None] > 0.5, clearances, np.inf)
        nearest = clearances.argmin(axis=-1)[..., None]  # (E, S, 1): the closest approach in the look-ahead
        clearance = np.take_along_axis(clearances, nearest, axis=-1)[..., 0]
        offset = np.take_along_axis(offsets, nearest[..., None], axis=2)[:, :, 0]
        normal = _normal(offset, sizes[:, :, 0], boxes[:, :, 0])
        push = gain.repulsion * np.clip(1 / np.maximum(clearance, FLOOR) - 1 / gain.influence, 0, None)
        asked = asked + np.sum(push[..., None] * (normal + gain.swirl * _around(normal, offset, to_goal)), axis=1)
        walls = robot.arena - np.abs(position)  # (E, 2): distance to the wall ahead along each axis
        asked -= (
            np.sign(position) * gain.repulsion * np.clip(1 / np.maximum(walls, FLOOR) - 1 / gain.influence, 0, None)
        )
        speed = np.linalg.norm(asked, axis=-1, keepdims=True)
        return asked * np.minimum(1.0, gain.speed / np.maximum(speed, FLOOR))


def _around(normal: np.ndarray, offset: np.ndarray, to_goal: np.ndarray) -> np.ndarray:
    """The swirl's direction (E, S, 2): along each obstacle's surface, around it on the side of the line from its
    centre to the goal where the robot is (an equilibrium in front of it becomes unstable, on a circle's side as on
    a box's flat face), as long as the goal lies behind the surface (the attraction points into it)."""
    behind = to_goal[:, None] + offset  # the goal relative to the obstacle's centre
    side = np.where(offset[..., 0] * behind[..., 1] - offset[..., 1] * behind[..., 0] < 0, -1.0, 1.0)
    heading = to_goal / np.maximum(np.linalg.norm(to_goal, axis=-1, keepdims=True), FLOOR)
    facing = np.clip(-np.sum(normal * heading[:, None], axis=-1), 0, None)
    return np.stack([-normal[..., 1], normal[..., 0]], axis=-1) * (side * facing)[..., None]


def _normal(offset: np.ndarray, sizes: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The unit gradient of the signed distance to each shape at `offset` (central differences)."""
    steps = NORMAL_STEP * np.eye(2)
    gradient = np.stack(
        [shape_distance(offset + step, sizes, boxes) - shape_distance(offset - step, sizes, boxes) for step in steps],
        axis=-1,
    )
    return gradient / np.maximum(np.linalg.norm(gradient, axis=-1, keepdims=True), FLOOR * NORMAL_STEP)


def _physics(model: mujoco.MjModel, pose: Mapping[int, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The inertia matrix (nv, nv) at the model's reference pose (with `pose`: qpos address -> value changed),
    and the generalised force each actuator's unit control exerts there (nu, nv), by differences about the
    middle of each control range (mujoco clamps controls to it; the supported robots' motors are linear)."""
    data = mujoco.MjData(model)
    for address, value in (pose or {}).items():
        data.qpos[address] = value
    low, high = model.actuator_ctrlrange.T
    limited = model.actuator_ctrllimited.astype(bool)
    middle, step = np.where(limited, (low + high) / 2, 0.0), np.where(limited, (high - low) / 4, 1.0)

    def forces(control: np.ndarray) -> np.ndarray:
        data.ctrl[:] = control
        mujoco.mj_forward(model, data)
        return data.qfrc_actuator.copy()

    at_middle = forces(middle)
    actuation = np.stack([(forces(middle + step * e) - at_middle) / s for e, s in zip(np.eye(model.nu), step)])
    inertia = np.empty((model.nv, model.nv))
    for row, unit in enumerate(np.eye(model.nv)):  # the matrix is symmetric: row i is M e_i
        mujoco.mj_mulM(model, data, inertia[row], unit)
    return inertia, actuation


def _dof(model: mujoco.MjModel, robot: envs.RobotSpec, component: int) -> int:
    """The degree of freedom of a state component's joint (a slide or hinge, as the supported robots have)."""
    return int(model.joint(robot.state[component].joint).dofadr[0])


class PointMassDrive:
    """Motors along the plane's axes: the controls that push with mass times the desired acceleration."""

    def __init__(self, robot: envs.RobotSpec, gain: Gains):
        model = mujoco.MjModel.from_xml_path(str(robot.scene))
        inertia, actuation = _physics(model)
        dofs = [_dof(model, robot, i) for i in robot.position_indices]
        mass, moment = inertia[np.ix_(dofs, dofs)], actuation[:, dofs]  # moment: force per unit control (nu, 2)
        self.robot = robot
        self.controls = np.linalg.pinv(moment.T) @ mass  # control per desired acceleration
        self.accelerations = np.linalg.solve(mass, moment.T)  # acceleration per control

    def __call__(self, state: np.ndarray, acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions in the action set, and the accelerations they give."""
        actions = self.robot.actions.project(acceleration @ self.controls.T)
        return actions, actions @ self.accelerations.T


class QuadrotorDrive:
    """The cascade: desired acceleration -> thrust vector -> total thrust and desired pitch -> PD on the pitch
    -> torque -> the two rotors' thrusts, projected onto the action set.

    From the MJCF: the mass and pitch inertia, gravity in the plane, each rotor's thrust along the body axis and
    torque about the pitch hinge (upright), and the side the thrust tips to as the pitch grows (the plane's first
    axis gets side * thrust * sin(pitch), its second thrust * cos(pitch))."""

    def __init__(self, robot: envs.RobotSpec, gain: Gains):
        model = mujoco.MjModel.from_xml_path(str(robot.scene))
        self.sin = next(i for i, c in enumerate(robot.state) if c.quantity == "sin")
        joint = robot.state[self.sin].joint
        self.cos, self.spin = (
            next(i for i, c in enumerate(robot.state) if (c.joint, c.quantity) == (joint, quantity))
            for quantity in ("cos", "velocity")
        )
        across, up = (_dof(model, robot, i) for i in robot.position_indices)
        turn = _dof(model, robot, self.sin)
        inertia, upright = _physics(model)
        _, tipped = _physics(model, {int(model.joint(joint).qposadr[0]): 0.1})
        self.robot, self.gain = robot, gain
        self.mass, self.pitch_inertia = inertia[across, across], inertia[turn, turn]
        self.gravity = model.opt.gravity[list(robot.plane)]
        self.lift = upright[:, [up, turn]].T  # controls -> (total thrust, torque)
        self.side = float(np.sign(tipped[:, across].sum()))

    def __call__(self, state: np.ndarray, acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions in the action set, and the accelerations they give at the current pitch."""
        gain = self.gain
        force = self.mass * (acceleration - self.gravity)  # the thrust vector that gives the acceleration
        wanted = np.clip(np.arctan2(self.side * force[:, 0], force[:, 1]), -gain.tilt, gain.tilt)
        sin, cos, spin = state[:, self.sin], state[:, self.cos], state[:, self.spin]
        thrust = self.side * sin * force[:, 0] + cos * force[:, 1]  # the thrust vector along the body axis
        frequency = gain.pitch_frequency
        torque = self.pitch_inertia * (frequency**2 * (wanted - np.arctan2(sin, cos)) - 2 * frequency * spin)
        actions = self.robot.actions.project(np.linalg.solve(self.lift, np.stack([thrust, torque])).T)
        given = (actions @ self.lift.T)[:, 0]
        return actions, given[:, None] * np.stack([self.side * sin, cos], axis=-1) / self.mass + self.gravity


DRIVES = {"point_mass": PointMassDrive, "quadrotor2d": QuadrotorDrive}

planner = PotentialField()
