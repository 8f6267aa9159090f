"""Goal reaching among obstacles, for any robot described by a `RobotSpec`, in dm_control style.

`NavigationPhysics` owns what changes between physics substeps: it moves the obstacles'
mocap bodies from the `ObstacleSchedule` before every substep and records any contact
between the robot and an obstacle found by a substep's collision pass; it also keeps the
robot's nominal model under a `Perturbation` (envs/perturb.py). `NavigationTask` draws the
episode, turns actions into controls, reports the safe-RL cost, and decides how the episode ends.
"""

from __future__ import annotations

import collections
import copy
import enum
import functools
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from envs import scene
from envs.obstacles import SCENARIOS, Layout, ObstacleSchedule, Scenario
from envs.perturb import Perturbation
from envs.robot import RobotSpec, StateMap

SNAPSHOT = mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
# docs/protocol.md, "Metrics": the radius that produced the paper's Table III, in the paper's arena; a
# robot's is scaled with its arena (`goal_radius_of`)
DEFAULT_GOAL_RADIUS = 0.5


def goal_radius_of(robot: RobotSpec) -> float:
    """The protocol's goal radius for `robot`: the paper's, scaled with its arena (`RobotSpec.length_scale`)."""
    return DEFAULT_GOAL_RADIUS * robot.length_scale


class Outcome(str, enum.Enum):
    """How an episode ended."""

    SUCCESS = "success"
    COLLISION = "collision"
    OUT_OF_BOUNDS = "out_of_bounds"
    TIMEOUT = "timeout"


class NavigationPhysics(dm_mujoco.Physics):
    """Physics of one robot in its arena with a pool of obstacle slots."""

    @classmethod
    def for_robot(
        cls, robot: RobotSpec, pool: scene.ObstaclePool = scene.ObstaclePool(), robot_radius: float | None = None
    ):
        physics = cls.from_model(wrapper.MjModel(scene.build_model(robot, pool, robot_radius)))
        physics._bind(robot, pool)
        return physics

    def _bind(self, robot: RobotSpec, pool: scene.ObstaclePool) -> None:
        model = self.model.ptr
        self.robot = robot
        self.pool = pool
        self.state_map = StateMap(robot, model)
        self._is_robot_geom = scene.robot_geoms(model, robot.body)
        box_names, circle_names = pool.slot_names()
        self._box_geoms = np.array([model.geom(n).id for n in box_names], dtype=int)
        self._circle_geoms = np.array([model.geom(n).id for n in circle_names], dtype=int)
        slots = np.concatenate([self._box_geoms, self._circle_geoms])
        self._is_obstacle_geom = np.zeros(model.ngeom, dtype=bool)
        self._is_obstacle_geom[slots] = True
        self._mocap_of_geom = model.body_mocapid[model.geom_bodyid]
        self._parked = model.body_pos[model.geom_bodyid[slots]].copy()  # where the scene put the slots: out of sight
        self._goal_mocap = model.body_mocapid[model.body(scene.GOAL).id]
        self._goal_geom = model.geom(scene.GOAL).id
        self._plane = list(robot.plane)
        bodies = scene.robot_bodies(model, robot.body)
        self._robot_bodies = np.flatnonzero(bodies)
        self._robot_dofs = np.flatnonzero(bodies[model.dof_bodyid])
        self._nominal = {  # what `perturb` scales, as the robot's file gives it
            "body_mass": model.body_mass[self._robot_bodies].copy(),
            "body_inertia": model.body_inertia[self._robot_bodies].copy(),
            "actuator_gainprm": model.actuator_gainprm[:, :3].copy(),
            "actuator_biasprm": model.actuator_biasprm[:, :3].copy(),
            "dof_damping": model.dof_damping[self._robot_dofs].copy(),
        }
        self.perturbation = Perturbation()
        self.set_obstacles(ObstacleSchedule(arena=robot.arena))
        self.goal = np.zeros(2)
        self.substep_clearance = np.inf

    # --- robot state -----------------------------------------------------------------------

    def robot_state(self) -> np.ndarray:
        """The paper's state vector, in the spec's order."""
        return self.state_map.state(self.data.ptr.qpos, self.data.ptr.qvel)

    def set_robot_state(self, state: np.ndarray) -> None:
        self.state_map.write(state, self.data.ptr.qpos, self.data.ptr.qvel)

    def robot_position(self) -> np.ndarray:
        return self.robot_state()[list(self.robot.position_indices)]

    def snapshot(self) -> np.ndarray:
        """What a frame shows (time, joints, velocities, obstacles and goal), to draw it again later
        without simulating: videos of an episode run in a batch are drawn from its snapshots."""
        state = np.empty(mujoco.mj_stateSize(self.model.ptr, SNAPSHOT))
        mujoco.mj_getState(self.model.ptr, self.data.ptr, state, SNAPSHOT)
        return state

    def restore(self, snapshot: np.ndarray) -> None:
        """Put the physics back where `snapshot` was taken (the same episode's model) and update its poses."""
        mujoco.mj_setState(self.model.ptr, self.data.ptr, np.asarray(snapshot, dtype=np.float64), SNAPSHOT)
        mujoco.mj_forward(self.model.ptr, self.data.ptr)

    # --- the robot's model: nominal or perturbed ------------------------------------------------

    def perturb(self, perturbation: Perturbation) -> None:
        """Give the robot `perturbation`'s mass and inertia, actuator gains and joint damping: the
        nominal values times its factors, so that perturbing again (at every reset) never compounds.
        Its delay and noise are the task's, not the physics'."""
        self._set_factors(self.model.ptr, perturbation)
        self.perturbation = perturbation

    def nominal_model(self) -> mujoco.MjModel:
        """A copy of this episode's model (its obstacles, its goal) with the robot's nominal mass,
        inertia, actuator gains and damping, whatever `perturb` did: the model a planner that
        knows the robot's file (the oracle's rollouts) plans with."""
        model = copy.copy(self.model.ptr)
        self._set_factors(model, Perturbation())
        return model

    def _set_factors(self, model: mujoco.MjModel, perturbation: Perturbation) -> None:
        """The nominal values times `perturbation`'s factors, written into `model` (this physics'
        or a copy of it); a factor of 1 writes the nominal value, bit for bit. A changed mass
        recomputes the constants MuJoCo derives from the masses (subtree masses, the solver's
        inverse weights: `mj_setConst`, on scratch data so that the episode's state stays)."""
        nominal, bodies, dofs = self._nominal, self._robot_bodies, self._robot_dofs
        masses = model.body_mass[bodies].copy()
        model.body_mass[bodies] = nominal["body_mass"] * perturbation.mass
        model.body_inertia[bodies] = nominal["body_inertia"] * perturbation.mass
        model.actuator_gainprm[:, :3] = nominal["actuator_gainprm"] * perturbation.gain
        model.actuator_biasprm[:, :3] = nominal["actuator_biasprm"] * perturbation.gain
        model.dof_damping[dofs] = nominal["dof_damping"] * perturbation.damping
        if not np.array_equal(masses, model.body_mass[bodies]):
            mujoco.mj_setConst(model, mujoco.MjData(model))

    # --- obstacles and goal ----------------------------------------------------------------

    def set_obstacles(self, schedule: ObstacleSchedule) -> None:
        """Give the schedule's obstacles slots of their shape; park and disarm the other slots."""
        boxes, circles = np.flatnonzero(schedule.is_box), np.flatnonzero(~schedule.is_box)
        if len(boxes) > self.pool.boxes or len(circles) > self.pool.circles:
            raise ValueError(
                f"layout has {len(boxes)} boxes and {len(circles)} circles, but the scene has slots for "
                f"{self.pool.boxes} and {self.pool.circles}; pass a larger pool"
            )
        model = self.model.ptr
        geoms = np.empty(len(schedule), dtype=int)
        geoms[boxes] = self._box_geoms[: len(boxes)]
        geoms[circles] = self._circle_geoms[: len(circles)]
        size = np.zeros((len(schedule), 3))
        normal = self.robot.normal_axis  # the extent along the normal is the scene's (envs/scene.py)
        size[boxes[:, None], self._plane] = schedule.sizes[boxes]
        size[boxes, normal] = model.geom_size[geoms[boxes], normal]
        size[circles, 0] = schedule.sizes[circles, 0]
        size[circles, 1] = model.geom_size[geoms[circles], 1]
        half_box = size.copy()
        half_box[circles] = np.stack([size[circles, 0], size[circles, 0], size[circles, 1]], axis=-1)
        model.geom_size[geoms] = size
        model.geom_aabb[geoms] = np.concatenate([np.zeros_like(half_box), half_box], axis=1)
        model.geom_rbound[geoms] = np.linalg.norm(size, axis=1)
        slots = np.concatenate([self._box_geoms, self._circle_geoms])
        armed = np.where(np.isin(slots, geoms), scene.TOUCH_OBSTACLE, 0)  # each slot is one geom on its own body
        model.geom_conaffinity[slots] = armed
        model.body_conaffinity[model.geom_bodyid[slots]] = armed
        model.geom_rgba[geoms] = np.where(schedule.moving[:, None], scene.MOVING_RGBA, scene.STATIC_RGBA)
        self.data.ptr.mocap_pos[self._mocap_of_geom[slots]] = self._parked
        self.schedule = schedule
        self._obstacle_mocaps = self._mocap_of_geom[geoms]
        self._moving = bool(schedule.moving.any())
        self._place_obstacles(self.data.ptr.time)
        self.collided = False  # touched an obstacle since the obstacles were set (the episode's start)
        self.touching = False  # touched one during the last `step`

    def _embed(self, planar: np.ndarray) -> np.ndarray:
        """Plane coordinates (..., 2) to world positions (..., 3) in the robot's plane."""
        world = np.zeros(planar.shape[:-1] + (3,))
        world[..., self._plane] = planar
        return world

    def _place_obstacles(self, time: float) -> None:
        self.data.ptr.mocap_pos[self._obstacle_mocaps] = self._embed(self.schedule.positions(time))

    def set_goal(self, goal: np.ndarray, radius: float) -> None:
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        self.data.ptr.mocap_pos[self._goal_mocap] = self._embed(self.goal)
        self.model.ptr.geom_size[self._goal_geom, 0] = radius

    def obstacle_observation(self) -> collections.OrderedDict:
        """The obstacles now, as fixed-size arrays (one row per slot) with a mask."""
        slots = self.pool.boxes + self.pool.circles
        n, time = len(self.schedule), self.data.ptr.time

        def padded(values: np.ndarray, width: int | None = 2) -> np.ndarray:
            out = np.zeros((slots, width) if width else slots)
            out[:n] = values
            return out

        positions, velocities = self.schedule.motion(time)
        return collections.OrderedDict(
            obstacle_position=padded(positions),
            obstacle_velocity=padded(velocities),
            obstacle_size=padded(self.schedule.sizes),
            obstacle_is_box=padded(self.schedule.is_box, None),
            obstacle_mask=padded(np.ones(n), None),
        )

    # --- stepping ----------------------------------------------------------------------------

    def step(self, nstep: int = 1) -> None:
        """Advance `nstep` substeps, moving obstacles before each and checking contacts at each.

        `substep_clearance` is then the smallest distance of the robot's bounding circle to an
        obstacle over these substeps (m; inf without obstacles), a measurement, not a rule;
        `touching` whether the robot touched an obstacle at one of them or in the forward pass after."""
        model, data = self.model.ptr, self.data.ptr
        self.substep_clearance = np.inf
        self.touching = False
        with self.check_invalid_state():
            if len(self.schedule) == 0:
                mujoco.mj_step(model, data, nstep)
            else:
                times = data.time + model.opt.timestep * np.arange(nstep + 1)
                track = self._embed(self.schedule.positions(times)) if self._moving else None
                qpos = np.empty((nstep, model.nq))
                for substep in range(nstep):
                    if track is not None:
                        data.mocap_pos[self._obstacle_mocaps] = track[substep]
                    mujoco.mj_step(model, data)
                    qpos[substep] = data.qpos
                    if data.ncon:
                        self._note_contacts()
                if track is not None:
                    data.mocap_pos[self._obstacle_mocaps] = track[nstep]
                positions = self.state_map.state(qpos, np.zeros((nstep, model.nv)))[
                    :, list(self.robot.position_indices)
                ]
                self.substep_clearance = (
                    float(self.schedule.signed_distance(positions, times[1:]).min()) - self.robot.radius
                )
            mujoco.mj_forward(model, data)
            if data.ncon:
                self._note_contacts()

    def _note_contacts(self) -> None:
        geoms = self.data.ptr.contact.geom
        found = bool((self._is_robot_geom[geoms].any(axis=1) & self._is_obstacle_geom[geoms].any(axis=1)).any())
        self.touching = self.touching or found
        self.collided = self.collided or found


class NavigationTask(base.Task):
    """Reach the goal without touching an obstacle or leaving the arena.

    Reward -d(p, g)^2. The episode ends with one `Outcome`: `collision` (a MuJoCo contact
    between the robot and an obstacle at any substep), `out_of_bounds` (the position leaves
    the arena), `success` (within `goal_radius` of the goal), or `timeout` after `max_steps`
    control steps (a truncation: discount 1). Commanded actions are projected onto the
    robot's action set before they reach the actuators.

    The safe-RL cost (Safety-Gymnasium's convention): after each step `cost` is 1.0 if the robot
    touched an obstacle at any of its substeps (`NavigationPhysics.touching`), else 0.0, and
    `cost_total` their sum over the episode. `terminate_on_collision=False` lets the episode go
    on after a contact (the robot pushed by MuJoCo's contacts), to end as success, out_of_bounds
    or timeout as if none had happened; the default, ending at the first contact, is the paper's.

    `perturb` (a `Perturbation`, a mapping such as {"mass": 2.0}, or None) changes the simulated
    robot, not the planner's models (envs/perturb.py): its factors go to the physics' model at
    every episode's start, its delay holds commands back by whole steps, its noise is added to
    the observed state only (`observed_state`; reward and termination read the true state).

    `initial_state="rest"` is the test-time start (at rest, upright, clear of obstacles);
    `"random"` draws the whole state uniformly from the state set (data collection, empty
    scenario only).

    A `layout` decides the obstacles instead of the scenario, which then only draws a missing
    start or goal; its obstacles must be of kinds the scenario has (`Layout.check_scenario`).

    `scenario` holds the rules in the paper's units (`SCENARIOS`); the task draws by
    `scenario.for_robot(robot)`, its `self.scenario`, and refuses a robot the scaled scenario's
    obstacles leave no gap for (`Scenario.check_robot`; not with a layout, which decides them).
    """

    def __init__(
        self,
        robot: RobotSpec,
        scenario: Scenario,
        layout: Layout | None = None,
        goal_radius: float | None = None,  # None: the robot's (`goal_radius_of`)
        initial_state: str = "rest",
        max_steps: int | None = None,
        random=None,
        terminate_on_collision: bool = True,
        perturb: Perturbation | dict | None = None,
    ):
        if initial_state not in ("rest", "random"):
            raise ValueError(f"initial_state must be 'rest' or 'random', got {initial_state!r}")
        scenario = scenario.for_robot(robot)
        if layout is not None:
            layout.check_scenario(scenario)
        else:
            scenario.check_robot(robot)
        obstacle_count = len(layout.obstacles) if layout is not None else sum(scenario.counts.values())
        if initial_state == "random" and obstacle_count:
            raise ValueError("initial_state='random' is the data-collection start and needs a layout without obstacles")
        goal_radius = goal_radius_of(robot) if goal_radius is None else goal_radius
        if not (np.isfinite(goal_radius) and goal_radius > 0):
            raise ValueError(f"goal_radius must be positive, got {goal_radius}")
        max_steps = robot.episode_steps if max_steps is None else int(max_steps)
        if max_steps <= 0:
            raise ValueError(f"max_steps must be positive, got {max_steps}")
        if not isinstance(terminate_on_collision, (bool, np.bool_)):
            raise TypeError(f"terminate_on_collision must be True or False, got {terminate_on_collision!r}")
        self.terminate_on_collision = bool(terminate_on_collision)
        self.perturbation = Perturbation.of(perturb)
        super().__init__(random=random)
        self.robot, self.scenario, self.layout = robot, scenario, layout
        self.goal_radius, self.initial_state, self.max_steps = float(goal_radius), initial_state, max_steps
        self.outcome: Outcome | None = None
        self.applied_action = np.zeros(robot.action_dim)
        self.steps = 0
        self.cost = self.cost_total = 0.0
        self._state = np.zeros(robot.state_dim)
        self.observed_state = self._state.copy()  # the last observation's state, its noise included
        self._commands: collections.deque[np.ndarray] = collections.deque()  # delayed, oldest first
        self._noise: np.random.RandomState | None = None

    def seed(self, seed: int | None) -> None:
        """Restart the task's random stream (a Gymnasium `reset(seed=...)`)."""
        self._random = np.random.RandomState(seed)

    def initialize_episode(self, physics: NavigationPhysics) -> None:
        physics.perturb(self.perturbation)
        random, layout, arena = self.random, self.layout, self.robot.arena
        obstacles = layout.obstacles if layout is not None else self.scenario.sample_obstacles(random, arena)
        if self.initial_state == "random":
            state = self.robot.random_state(random)
            start = state[list(self.robot.position_indices)]
        elif layout is not None and layout.start is not None:
            start = np.asarray(layout.start)
            state = self.robot.rest_state(start)
        else:
            start = self._sample(lambda: self.scenario.sample_start(random, obstacles), "start")
            state = self.robot.rest_state(start)
        if layout is not None and layout.goal is not None:
            goal = np.asarray(layout.goal)
        else:
            goal = self._sample(lambda: self.scenario.sample_goal(random, obstacles, start, self.goal_radius), "goal")
        physics.set_obstacles(obstacles)
        physics.set_robot_state(state)
        physics.set_goal(goal, self.goal_radius)
        self._state = physics.robot_state()
        self.outcome, self.steps = None, 0
        self.cost = self.cost_total = 0.0
        self.applied_action = np.zeros(self.robot.action_dim)
        delay, noise = self.perturbation.delay, self.perturbation.noise
        self._commands = collections.deque(np.zeros(self.robot.action_dim) for _ in range(delay))
        # drawn last, and only with noise, so that the episode (and a noiseless one) is drawn alike
        self._noise = np.random.RandomState(random.randint(2**31)) if noise > 0 else None

    def _sample(self, draw, what: str) -> np.ndarray:
        """A start or goal drawn by the scenario's rules; with a layout, a failure is the layout's."""
        try:
            return draw()
        except RuntimeError:
            if self.layout is None:
                raise
            scenario = self.scenario
            clearance = scenario.start_clearance if what == "start" else scenario.goal_clearance
            raise ValueError(
                f"the layout leaves no room for a {what}: none of {scenario.max_tries} random positions keeps "
                f"{clearance} m from its obstacles "
                f"(scenario {scenario.name!r}'s rule); give the layout a '{what}', or fewer or smaller obstacles"
            ) from None

    def action_spec(self, physics: NavigationPhysics) -> specs.BoundedArray:
        low, high = self.robot.action_bounds
        names = [physics.model.id2name(i, "actuator") for i in range(physics.model.nu)]
        return specs.BoundedArray((self.robot.action_dim,), np.float64, low, high, name="\t".join(names))

    def before_step(self, action, physics: NavigationPhysics) -> None:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.robot.action_dim,):
            raise ValueError(
                f"{self.robot.name}: action must have shape ({self.robot.action_dim},), got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"{self.robot.name}: action must be finite, got {action}")
        if self._commands:  # a delay: the command of `delay` steps ago runs now
            self._commands.append(action)
            action = self._commands.popleft()
        self.applied_action = self.robot.actions.project(action)
        physics.set_control(self.applied_action)
        self.steps += 1

    def after_step(self, physics: NavigationPhysics) -> None:
        self._state = physics.robot_state()  # read once; reward, termination and observation share it
        self.cost = float(physics.touching)
        self.cost_total += self.cost

    def _position(self) -> np.ndarray:
        return self._state[list(self.robot.position_indices)]

    def get_observation(self, physics: NavigationPhysics) -> collections.OrderedDict:
        state = self._state.copy()
        if self._noise is not None:  # one draw per observation
            state += self._noise.normal(0.0, self.perturbation.noise, state.shape)
        self.observed_state = state.copy()
        observation = collections.OrderedDict(state=state, goal=physics.goal.copy())
        observation.update(physics.obstacle_observation())
        return observation

    def get_reward(self, physics: NavigationPhysics) -> float:
        return -float(np.sum((self._position() - physics.goal) ** 2))

    def get_termination(self, physics: NavigationPhysics) -> float | None:
        position = self._position()
        if physics.collided and self.terminate_on_collision:
            self.outcome = Outcome.COLLISION
        elif not self.robot.in_arena(position):
            self.outcome = Outcome.OUT_OF_BOUNDS
        elif np.linalg.norm(position - physics.goal) <= self.goal_radius:
            self.outcome = Outcome.SUCCESS
        elif self.steps >= self.max_steps:
            self.outcome = Outcome.TIMEOUT
            return 1.0
        else:
            return None
        return 0.0


def make_environment(
    robot: RobotSpec,
    scenario: str,
    layout: Layout | str | Path | None = None,
    robot_radius: float | None = None,
    pool: scene.ObstaclePool | None = None,
    environment_kwargs: dict | None = None,
    **task_kwargs,
) -> control.Environment:
    """One environment: `layout` (a `Layout` or a JSON file) fixes the obstacles, and the start
    and goal where it gives them, instead of drawing them from the scenario; the scenario must
    have every kind of obstacle the layout holds (moving ones: "dynamic")."""
    if isinstance(layout, (str, Path)):
        layout = Layout.load(layout, robot.arena)
    if layout is not None:
        layout.check_clearance(robot.radius if robot_radius is None else robot_radius)
    if pool is None:  # slots for the most obstacles of each shape the scenario draws or the layout holds
        default, most = scene.ObstaclePool(), SCENARIOS[scenario].counts
        boxes = layout.obstacles.is_box if layout is not None else np.zeros(0, dtype=bool)
        pool = scene.ObstaclePool(
            max(default.boxes, most["box"], int(boxes.sum())), max(default.circles, most["circle"], int((~boxes).sum()))
        )
    physics = NavigationPhysics.for_robot(robot, pool, robot_radius)
    if robot_radius is not None:  # the spec the task and its users read agrees with the resized geom
        robot = replace(robot, radius=scene.bounding_radius(physics.model.ptr, robot.plane, robot.body))
        physics.robot = robot
    task = NavigationTask(robot, SCENARIOS[scenario], layout=layout, **task_kwargs)
    return control.Environment(physics, task, control_timestep=robot.control_timestep, **(environment_kwargs or {}))


def make_suite(robot: RobotSpec) -> containers.TaggedTasks:
    """A dm_control task registry with one task per scenario of `SCENARIOS`."""
    suite = containers.TaggedTasks()
    for name in SCENARIOS:
        add_task(suite, robot, name)
    return suite


def add_task(suite: containers.TaggedTasks, robot: RobotSpec, scenario: str) -> None:
    """`robot`'s task in `scenario`, added to its `suite` (by `make_suite`, or by `envs.register_scenario` later)."""
    factory = functools.partial(make_environment, robot, scenario)
    factory.__name__ = scenario
    suite.add("benchmark", "dynamic" if SCENARIOS[scenario].moving_count else "static")(factory)
