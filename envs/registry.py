"""The registry of robots and their tasks, as in `dm_control.suite`.

`register(spec)` checks a robot's spec against its MJCF, then makes its tasks (one per
scenario) and its Gymnasium ids `safediff/<Title>-<Scenario>-v0`; the built-in robots are
registered this way too. `robot_spec(name)` finds a robot by its registered name, among the
`safediff.robots` entry points of the installed packages (the plugin convention: the entry
point names a `RobotSpec`), or as `module:ATTRIBUTE` (an importable module holding a spec).

`import envs` registers the installed plugins (`register_plugins`), so that their Gymnasium ids
exist in a fresh interpreter, as `gymnasium.make("envs:safediff/<Title>-<Scenario>-v0")` needs.
An id holds the spec's title, and only the plugin's module knows it, so each plugin is imported
and checked then (about 5 ms for the example unicycle), not when its environment is made; a
plugin that fails is skipped with a `PluginWarning` rather than breaking `import envs`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from dataclasses import replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Mapping

import gymnasium
import mujoco
import numpy as np
from envs import scene
from envs.imports import entry_point_names, import_object, is_reference, load_entry_points
from envs.obstacles import _SCENARIOS, SCENARIOS, Layout, Scenario
from envs.exploration import warn_if_saturating
from envs.robot import RobotSpec

if TYPE_CHECKING:
    from dm_control.rl import control
    from dm_control.utils import containers

ENTRY_POINT_GROUP = "safediff.robots"
RADIUS_TOLERANCE = 1e-3  # m: how far a spec's radius may be from its MJCF's
SCENARIO_NAME = re.compile(r"[a-z][a-z0-9_]*")  # one word of a Gymnasium id, `safediff/<Title>-<Name>-v0`

_ROBOTS: dict[str, RobotSpec] = {}
_SUITES: dict[str, containers.TaggedTasks] = {}  # made at a robot's first `load`: they import dm_control
ROBOTS: Mapping[str, RobotSpec] = MappingProxyType(_ROBOTS)  # live, read-only: robots registered so far


class PluginWarning(UserWarning):
    """An installed robot plugin that `import envs` skipped: its entry point failed to give a robot."""


class SpecError(ValueError):
    """A robot spec that breaks one of the rules its MJCF must satisfy."""

    def __init__(self, robot: str, rule: str, problem: str, fix: str):
        super().__init__(f"robot {robot!r} breaks the rule '{rule}': {problem}; fix: {fix}")
        self.rule = rule


def register(spec: RobotSpec) -> RobotSpec:
    """Check `spec` against its MJCF and add the robot; returns the registered spec (with the
    radius measured from the MJCF where the spec gives none). Registering the same robot again
    (same name, title and scene, e.g. a module imported twice) returns the registered one."""
    if not isinstance(spec, RobotSpec):
        raise TypeError(f"register takes an envs.RobotSpec, got {type(spec).__name__}")
    existing = _ROBOTS.get(spec.name)
    if existing is not None:
        if (existing.title, existing.scene) == (spec.title, spec.scene):
            return existing
        raise ValueError(
            f"a robot named {spec.name!r} is already registered (scene {existing.scene}); give the new one another name"
        )
    checked = check(spec)
    _ROBOTS[spec.name] = checked
    for scenario in SCENARIOS:
        _register_gym_id(checked, scenario)
    return checked


def _register_gym_id(robot: RobotSpec, scenario: str) -> None:
    gymnasium.register(
        id=gym_id(robot, scenario),
        entry_point="envs.gym_env:NavigationEnv",
        kwargs={"robot": robot.name, "scenario": scenario},
    )


def register_scenario(rules: Scenario) -> Scenario:
    """Add a random scenario: every robot registered so far gets its task (`load(robot, name)`) and its
    Gymnasium id (`gym_id`), and every robot registered later gets them too. Registering an equal
    scenario again (a module imported twice) returns the registered one."""
    if not isinstance(rules, Scenario):
        raise TypeError(f"register_scenario takes an envs.Scenario, got {type(rules).__name__}")
    if not (isinstance(rules.name, str) and SCENARIO_NAME.fullmatch(rules.name)):
        raise ValueError(
            f"scenario name {rules.name!r} is not a lower-case identifier (letters, digits, underscores, starting "
            "with a letter), which its Gymnasium ids and --scenario need; e.g. 'narrow_doors'"
        )
    existing = SCENARIOS.get(rules.name)
    if existing is not None:
        if existing == rules:
            return existing
        raise ValueError(
            f"a different scenario named {rules.name!r} is already registered ({existing!r}); give the new one "
            "another name"
        )
    _SCENARIOS[rules.name] = rules
    for name, robot in _ROBOTS.items():
        if name in _SUITES:
            from envs.navigation import add_task

            add_task(_SUITES[name], robot, rules.name)
        _register_gym_id(robot, rules.name)
    return rules


def scenario(name: str) -> Scenario:
    """A registered scenario, else `module:ATTRIBUTE`: an importable module's `envs.Scenario`, registered on the way."""
    if name in SCENARIOS:
        return SCENARIOS[name]
    registered = f"registered scenarios: {sorted(SCENARIOS)}"
    if is_reference(name):
        return register_scenario(_import(name, Scenario, "scenario", f"; {registered}"))
    raise ValueError(
        f"unknown scenario {name!r}; {registered}, or module:ATTRIBUTE naming an envs.Scenario in an importable module"
    )


_scenario = scenario  # `load`'s argument of the same name hides it there


def robot_spec(name: str) -> RobotSpec:
    """A registered robot, else one from an installed package's entry point, else `module:ATTRIBUTE`."""
    if name in _ROBOTS:
        return _ROBOTS[name]
    if is_reference(name):
        return register(_import(name, RobotSpec, "robot"))
    plugins = entry_point_names(ENTRY_POINT_GROUP)
    if name in plugins:
        return _register_entry(plugins[name])
    known = sorted(set(_ROBOTS) | set(plugins))
    raise ValueError(
        f"unknown robot {name!r}; valid robots: {known}, or module:ATTRIBUTE naming a RobotSpec in an importable module"
    )


def register_plugins() -> None:
    """Register the robot of every installed `safediff.robots` entry point (`import envs` calls this).

    A plugin that fails (its module does not import, its spec breaks a rule, its name is taken) is
    skipped with a `PluginWarning` naming the entry point and the error; `robot_spec(name)` raises
    that error again. A plugin whose module is partway through its own import (it imported `envs`
    first) is left to register itself, as the example unicycle does, or to `robot_spec(name)`.
    """
    load_entry_points(ENTRY_POINT_GROUP, _register_entry, PluginWarning)


def _register_entry(entry: importlib.metadata.EntryPoint) -> RobotSpec:
    spec = entry.load()
    if not isinstance(spec, RobotSpec) or spec.name != entry.name:
        raise ValueError(
            f"entry point {entry.name!r} of group {ENTRY_POINT_GROUP!r} ({entry.value}) must name a RobotSpec "
            f"called {entry.name!r}, got {spec!r:.80}"
        )
    return register(spec)


def _import(reference: str, kind: type, what: str, known: str = ""):
    """The `kind` object that `reference`, `module:ATTRIBUTE`, names (`envs.imports`); the errors say what the
    reference is (`what`) and end with `known`."""
    found = import_object(reference, what, known)
    if not isinstance(found, kind):
        module_name, _, attribute = reference.partition(":")
        raise ValueError(
            f"{what} {reference!r}: {module_name}.{attribute} is {type(found).__name__}, not an envs.{kind.__name__}"
            f"{known}"
        )
    return found


def _suite(robot: str) -> containers.TaggedTasks:
    """The dm_control task registry of a registered robot, one task per scenario, made at its first use."""
    if robot not in _SUITES:
        from envs.navigation import make_suite  # here: dm_control takes a while to import, and --help needs none

        _SUITES[robot] = make_suite(_ROBOTS[robot])
    return _SUITES[robot]


def all_tasks() -> tuple[tuple[str, str], ...]:
    return tuple((robot, task) for robot in _ROBOTS for task in _suite(robot))


def gym_id(robot: RobotSpec, scenario: str) -> str:
    return f"safediff/{robot.title}-{scenario.capitalize()}-v0"


def gym_ids() -> tuple[str, ...]:
    return tuple(gym_id(robot, scenario) for robot in _ROBOTS.values() for scenario in SCENARIOS)


def load(
    robot: str, scenario: str, task_kwargs: dict | None = None, environment_kwargs: dict | None = None
) -> control.Environment:
    """A dm_control environment for `robot` in `scenario`; the seed goes in as `task_kwargs={'random': seed}`.

    Other task options: `goal_radius`, `initial_state` ('rest' or 'random'), `max_steps`,
    `layout` (a `Layout` or a JSON file), `robot_radius` (robots with a `radius_geom`), `pool`,
    `terminate_on_collision` (False: go on after a contact, counting its cost), `perturb` (an
    `envs.Perturbation` or a mapping of its names). `scenario` is a registered name or
    `module:ATTRIBUTE` (see `scenario`).
    """
    suite = _suite(robot_spec(robot).name)
    return suite[_scenario(scenario).name](environment_kwargs=environment_kwargs, **(task_kwargs or {}))


def draw_layout(robot: str, scenario: str, seed: int) -> Layout:
    """The layout (obstacles, start, goal) of the episode `load(robot, scenario, task_kwargs={'random': seed})`
    draws at its reset: evaluated on it, the robot meets that episode again."""
    env = load(robot, scenario, task_kwargs={"random": seed})
    env.reset()
    physics = env.physics
    return Layout(physics.schedule, tuple(physics.robot_position()), tuple(physics.goal))


def check(spec: RobotSpec) -> RobotSpec:
    """`spec` checked against its compiled MJCF, rule by rule; with its radius measured there if it gives none."""
    fail = lambda rule, problem, fix: SpecError(spec.name, rule, problem, fix)  # noqa: E731
    if not spec.title.isidentifier():
        raise fail(
            "title is a Gymnasium name",
            f"title {spec.title!r} is not an identifier",
            "use CamelCase letters and digits, e.g. 'PointMass'",
        )
    try:
        model = scene.build_model(spec)
    except FileNotFoundError as error:
        raise fail(
            "the robot file exists",
            str(error),
            "point RobotSpec.scene at the robot's MJCF file: an absolute path, or one relative to RobotSpec(base=...)",
        ) from None
    except KeyError:  # scene.build_model looks up the body `spec.body`
        raise fail(
            "the robot's body exists",
            f"the file has no body {spec.body!r}; its top-level bodies are {scene.top_level_bodies(spec)}",
            "set RobotSpec.body to the name of the robot's root body (every geom below it that collides is the robot)",
        ) from None
    except ValueError as error:
        raise fail(
            "the arena builds", f"the arena cannot be built around the robot's file: {error}", "fix the MJCF"
        ) from None
    if spec.camera is not None and not _has(model.camera, spec.camera):
        cameras = [model.camera(i).name for i in range(model.ncam)]
        raise fail(
            "the camera exists",
            f"no camera {spec.camera!r} in the robot's file or the arena (they have {cameras})",
            f"name one of them, or leave RobotSpec.camera None for the arena's view ({scene.CAMERA!r})",
        )
    flags = {"contact": mujoco.mjtDisableBit.mjDSBL_CONTACT, "constraint": mujoco.mjtDisableBit.mjDSBL_CONSTRAINT}
    disabled = [name for name, flag in flags.items() if model.opt.disableflags & flag]
    if disabled:
        attributes = " ".join(f'{name}="disable"' for name in disabled)
        raise fail(
            "contacts are on",
            f"the file's <option> disables {' and '.join(disabled)}, so no collision with an obstacle could be seen",
            f"remove <flag {attributes}/> from the file's <option>",
        )
    path, body = [], model.body(spec.body).id
    while body != 0:
        path.append(body)
        body = model.body_parentid[body]
    if not model.body_jntnum[path].any():
        raise fail(
            "the robot moves",
            f"no joint between the body {spec.body!r} and the world: the robot is welded to the world",
            f"give the body {spec.body!r} its joints (slide joints along the plane, or a free joint)",
        )
    _check_joints(spec, model, fail)
    _check_actuators(spec, model, fail)
    warn_if_saturating(spec.name, spec.actions, model)
    substeps = spec.control_timestep / model.opt.timestep
    if not np.isclose(substeps, round(substeps)) or round(substeps) < 1:
        raise fail(
            "control timestep",
            f"control_timestep {spec.control_timestep} s is not a multiple of the physics timestep "
            f"{model.opt.timestep} s",
            "change one of them",
        )
    if spec.radius_geom is not None and (
        not _has(model.geom, spec.radius_geom)
        or int(model.geom(spec.radius_geom).type[0]) != int(mujoco.mjtGeom.mjGEOM_SPHERE)
        or not scene.robot_geoms(model, spec.body)[model.geom(spec.radius_geom).id]
    ):
        raise fail(
            "radius_geom is the robot's sphere",
            f"radius_geom {spec.radius_geom!r} is not a sphere geom of the robot",
            f"name a sphere geom below the body {spec.body!r} that collides, or leave radius_geom None",
        )
    measured = scene.bounding_radius(model, spec.plane, spec.body)
    if spec.radius is None:
        return replace(spec, radius=measured)
    if abs(spec.radius - measured) > RADIUS_TOLERANCE:
        raise fail(
            "the radius is the MJCF's",
            f"radius {spec.radius} m, but the robot's geoms reach {measured:.4f} m from its position in the plane",
            "leave radius None to use the MJCF's",
        )
    return spec


_KINDS = {
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
}
_READS = {  # what a state entry may read of each kind of joint
    "slide": ("position", "velocity"),
    "hinge": ("position", "velocity", "sin", "cos"),
    "ball": ("sin", "cos", "angular_velocity"),
    "free": ("position", "velocity", "sin", "cos", "angular_velocity"),
}
_RATES = {  # (quantity, on a hinge) -> the rate entry it needs
    **{("position", hinge): "velocity" for hinge in (False, True)},
    ("sin", True): "velocity",
    ("cos", True): "velocity",
    ("sin", False): "angular_velocity",
    ("cos", False): "angular_velocity",
}


def _check_joints(spec: RobotSpec, model: mujoco.MjModel, fail) -> None:
    """The state's joints: the robot's own, read as their kind allows, Markov, and moving it across the arena."""
    body = spec.body
    in_robot = scene.robot_bodies(model, body)
    kinds = {}
    for component in spec.state:
        if not _has(model.joint, component.joint):
            raise fail(
                "state joints exist",
                f"state component {component.name!r} reads joint {component.joint!r}, which the scene lacks",
                "name a joint of the robot",
            )
        joint = model.joint(component.joint)
        kind = kinds[component.joint] = _KINDS[int(joint.type[0])]
        if component.quantity not in _READS[kind]:
            readers = [k for k, reads in _READS.items() if component.quantity in reads]
            raise fail(
                "joint types",
                f"state component {component.name!r} ({component.quantity}) reads joint {component.joint!r} of type "
                f"{kind}, which gives {', '.join(_READS[kind])}",
                f"read a {component.quantity} entry from a joint of type {', '.join(readers)}",
            )
        if kind in ("slide", "hinge") and component.axis is not None:
            raise fail(
                "world axes for free and ball joints only",
                f"state component {component.name!r} gives axis={component.axis}, but joint {component.joint!r} is a "
                f"{kind} joint, which moves along its own axis",
                "leave axis out for slide and hinge joints (their axis is the MJCF's)",
            )
        if kind in ("ball", "free") and component.axis is None:
            raise fail(
                "world axes for free and ball joints only",
                f"state component {component.name!r} reads the {kind} joint {component.joint!r} without an axis",
                "give axis=0, 1 or 2: the world axis the entry reads along (position, velocity) or about (sin, cos, "
                "angular_velocity)",
            )
        if not in_robot[joint.bodyid[0]]:
            raise fail(
                "state joints belong to the robot",
                f"joint {component.joint!r} is not in the subtree of the robot's body {body!r}",
                "read the state from the robot's own joints",
            )
        if kind == "ball":
            _check_fixed_frame(model, int(joint.id), fail)
    _check_angles(spec, kinds, fail)
    _check_rates(spec, kinds, fail)
    _check_position(spec, model, kinds, fail)


def _turning_above(model: mujoco.MjModel, joint: int, own_body: bool) -> list[int]:
    """The joints that turn `joint`'s frame (hinge, ball, free): in the bodies above its body, and in
    its own body those before it, or with `own_body` any other (they turn the body itself)."""
    body, above = model.jnt_bodyid[joint], set()
    parent = model.body_parentid[body]
    while parent != 0:
        above.add(parent)
        parent = model.body_parentid[parent]
    return [
        j
        for j in range(model.njnt)
        if j != joint
        and _KINDS[int(model.jnt_type[j])] != "slide"
        and (model.jnt_bodyid[j] in above or (model.jnt_bodyid[j] == body and (own_body or j < joint)))
    ]


def _check_fixed_frame(model: mujoco.MjModel, ball: int, fail) -> None:
    """A ball joint's world heading is its own only where nothing else turns its body (slides only)."""
    turning = _turning_above(model, ball, own_body=True)
    if turning:
        raise fail(
            "ball joints turn in a fixed frame",
            f"ball joint {model.joint(ball).name!r} turns with joint {model.joint(turning[0]).name!r}, so its "
            "heading about a world axis is not its own",
            "read the heading from the joint that turns the robot (a hinge, or the root body's free joint)",
        )


def _check_angles(spec: RobotSpec, kinds: dict[str, str], fail) -> None:
    """Each angle is one (sin, cos) pair, and a free or ball joint has at most one heading."""
    angles = {(c.joint, c.axis) for c in spec.state if c.quantity in ("sin", "cos")}
    for joint, axis in sorted(angles, key=str):
        counts = [sum((c.joint, c.axis, c.quantity) == (joint, axis, q) for c in spec.state) for q in ("sin", "cos")]
        if counts != [1, 1]:
            about = "" if axis is None else f" about axis {'xyz'[axis]}"
            raise fail(
                "each angle is a sin and a cos",
                f"the angle of joint {joint!r}{about} has {counts[0]} sin and {counts[1]} cos entries",
                "give it exactly one sin and one cos entry (the angle is their atan2)",
            )
    for joint in sorted({joint for joint, axis in angles if axis is not None}):
        axes = sorted(axis for j, axis in angles if j == joint)
        if len(axes) > 1:
            raise fail(
                "one heading per free or ball joint",
                f"the {kinds[joint]} joint {joint!r} has headings about axes {['xyz'[a] for a in axes]}, and turns "
                "about several axes do not come apart into one angle each",
                "read one heading (axis=2, the yaw, for a robot on a floor in the x-y plane)",
            )


def _check_rates(spec: RobotSpec, kinds: dict[str, str], fail) -> None:
    """The state is Markov: each position or angle entry has the rate of the same joint along the same axis."""
    have = {(c.joint, c.axis, c.quantity) for c in spec.state}
    for component in spec.state:
        rate = _RATES.get((component.quantity, kinds[component.joint] == "hinge"))
        if rate is None or (component.joint, component.axis, rate) in have:
            continue
        along = "" if component.axis is None else f", axis={component.axis}"
        raise fail(
            "every position joint has its velocity",
            f"state component {component.name!r} ({component.quantity} of joint {component.joint!r}{along}) has no "
            f"{rate} entry of the same joint{' along the same axis' if along else ''}",
            f"add StateComponent(name, {component.joint!r}, {rate!r}, bound{along}): the state must be Markov",
        )


def _check_position(spec: RobotSpec, model: mujoco.MjModel, kinds: dict[str, str], fail) -> None:
    """Each planar position entry moves the robot along its plane axis, across the whole arena."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for name, axis in zip(spec.position, spec.plane):
        component = spec.state[spec.state_names.index(name)]
        joint, kind = model.joint(component.joint), kinds[component.joint]
        along = component.quantity == "position" and (
            (kind == "slide" and np.allclose(data.xaxis[joint.id], np.eye(3)[axis], atol=1e-6))
            or (kind == "free" and component.axis == axis)
        )
        if not along:
            raise fail(
                "the planar position is along the plane",
                f"position entry {name!r} must be the position of a slide joint along world axis {'xyz'[axis]}, or a "
                f"free joint's translation with axis={axis} (plane {spec.plane})",
                f"give joint {component.joint!r} type='slide' and axis along {'xyz'[axis]}, read a free joint with "
                f"axis={axis}, or change RobotSpec.plane",
            )
        turning = _turning_above(model, joint.id, own_body=False) if kind == "slide" else []
        if turning:
            raise fail(
                "the planar position is along the plane",
                f"position entry {name!r} reads slide joint {component.joint!r}, which joint "
                f"{model.joint(turning[0]).name!r} above it turns off world axis {'xyz'[axis]}",
                "read the position from slide joints that nothing turns (before any hinge, in the robot's root body), "
                "or from the root body's free joint",
            )
        reading = model.qpos0[joint.qposadr[0] + (axis if kind == "free" else 0)]
        where = data.xpos[model.body(spec.body).id, axis]
        if abs(reading - where) > 1e-9:
            raise fail(
                "the planar position is the robot's",
                f"at the file's reference pose position entry {name!r} reads {reading:g} m, but the robot's body "
                f"{spec.body!r} is at {where:g} m along {'xyz'[axis]}",
                f"place the robot's body at {'xyz'[axis]} = 0 in its file, or give joint {component.joint!r} "
                f'ref="{where:g}"',
            )
        low, high = joint.range
        if kind == "slide" and joint.limited[0] and (low > -spec.arena or high < spec.arena):
            raise fail(
                "the joints cross the arena",
                f"slide joint {component.joint!r} (position entry {name!r}) is limited to [{low:g}, {high:g}] m, "
                f"narrower than the arena's ±{spec.arena:g} m: the robot would stop at a wall no one sees",
                f"widen its range to at least ±{spec.arena:g} (or drop it), or give RobotSpec a smaller arena",
            )


def _has(lookup, name: str) -> bool:
    try:
        lookup(name)
    except KeyError:
        return False
    return True


def _check_actuators(spec: RobotSpec, model: mujoco.MjModel, fail) -> None:
    """Action entry i drives actuator i, of any kind (motor or servo, on a joint, tendon or site, with
    its gear and forcerange) that has no activation state, within its ctrlrange."""
    names = [model.actuator(i).name or f"#{i}" for i in range(model.nu)]
    if spec.action_dim > model.nu:
        raise fail(
            "one actuator per action entry",
            f"no actuator for action entries {list(range(model.nu, spec.action_dim))}: the action set has "
            f"{spec.action_dim} entries and the scene {model.nu} actuators {names}",
            "add an <actuator> for each action entry, in the action's order, or give the ActionSet fewer entries",
        )
    if spec.action_dim < model.nu:
        raise fail(
            "one actuator per action entry",
            f"no action entry for actuators {names[spec.action_dim :]}: the action set has {spec.action_dim} entries "
            f"and the scene {model.nu} actuators",
            "give the ActionSet one entry per actuator, in the actuators' order, or remove the extra actuators",
        )
    stateful = np.flatnonzero(model.actuator_actnum > 0)
    if stateful.size:
        raise fail(
            "actuators have no state of their own",
            f"actuators {[names[i] for i in stateful]} have activation dynamics "
            f"({', '.join(mujoco.mjtDyn(model.actuator_dyntype[i]).name for i in stateful)}), a state the robot's "
            "state does not hold, so the planner could not know it",
            "use actuators whose force follows the control at once: motor, position or velocity without timeconst, "
            "general with dyntype='none'",
        )
    low, high = spec.action_bounds
    limited = model.actuator_ctrllimited.astype(bool)
    ranges = model.actuator_ctrlrange
    outside = limited & ((low < ranges[:, 0] - 1e-6) | (high > ranges[:, 1] + 1e-6))
    if outside.any():
        first = int(np.flatnonzero(outside)[0])
        raise fail(
            "the action set fits the ctrlrange",
            f"actuator {model.actuator(first).name!r} has ctrlrange {ranges[first].tolist()} but the action set "
            f"reaches [{low[first]:g}, {high[first]:g}] (MuJoCo would clip silently)",
            "widen ctrlrange to the action set's bounding box, or shrink the action set",
        )
