"""Planners from outside the package (`safediff.planning.outside`): one defined here, registered by an
entry point or named `module:ATTRIBUTE`, runs through `safediff evaluate` and `reproduce` with the same
episodes and metrics as the built-in method it behaves as; a Gymnasium policy gives exactly the
episodes of a plain loop over `gymnasium.make`; a planner that returns nonsense is refused."""

import json

import gymnasium
import numpy as np
import pytest

import envs
from safediff import paths
from safediff.cli import main
from safediff.evaluation.episodes import run_episodes
from safediff.models.checkpoint import Models
from safediff.planning import GymnasiumPolicy, MethodWarning, PlannerConfig, load_method, methods
from safediff.planning.mppi import LearnedMPC
from safediff.planning.methods import as_method
from safediff.reproduce.driver import reproduce
from helpers import tiny_reproduction

SHORT = 4
MODULE = __name__  # pytest imports this file by its name: `--method test_outside_methods:...` finds it


class OutsideMPPI:
    """MPPI on the learned forward model, written as a planner from outside the package."""

    name = "outside_mppi"
    models: Models | None = None  # given by the test, as a user's planner would load its own
    config = PlannerConfig(method="mppi")

    def reset(self, robot: envs.RobotSpec, seeds) -> None:
        self.inner = LearnedMPC(self.models, self.config, list(seeds))
        self.robot = robot

    def act(self, observations, episodes) -> np.ndarray:
        actions = self.inner.act(observations, episodes)
        last = self.inner.last
        chosen = last.plans[np.arange(len(episodes)), last.chosen]
        self.plans = chosen[..., list(self.robot.position_indices)]
        return actions


planner = OutsideMPPI()
entry_planner = OutsideMPPI()  # the same for the entry point, which names its method


def still(observation: np.ndarray) -> np.ndarray:
    """A Gymnasium policy that ignores what it sees."""
    return np.array([0.3, -0.2])


def towards_goal(observation: np.ndarray) -> np.ndarray:
    """A Gymnasium policy that reads the flat observation: a damped pull towards the goal."""
    state = envs.unflatten_observation(envs.ROBOTS["point_mass"], observation)
    position, velocity = state["state"][:2], state["state"][2:4]
    return np.clip(2.0 * (state["goal"] - position) - 1.5 * velocity, -1.0, 1.0)


class WrongShape:
    def reset(self, robot, seeds) -> None:
        pass

    def act(self, observations, episodes) -> np.ndarray:
        return np.zeros((len(episodes), 3))


wrong_shape = WrongShape()


@pytest.fixture
def registry(monkeypatch, smoke_models):
    """The registry as the package leaves it, restored after the test; the outside MPPI given its models."""
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    monkeypatch.setattr(OutsideMPPI, "models", smoke_models["states"])


def _evaluate(method: str, folder: str, tmp_path, *options: str) -> dict:
    results = tmp_path / f"{method.replace(':', '-')}.json"
    command = ["evaluate", "--robot", "point_mass", "--scenario", "static", "--method", method, "--episodes", "3"]
    assert main([*command, "--max-steps", str(SHORT), "--models", folder, "--json", str(results), *options]) == 0
    return json.loads(results.read_text())


def _same_episodes(outside: dict, built_in: dict) -> None:
    """Everything but the method's name, its source and the wall time is the built-in method's."""
    differ = {"method", "settings", "latency_ms", "method_source", "checkpoint", "models"}
    assert {k: v for k, v in outside.items() if k not in differ} == {
        k: v for k, v in built_in.items() if k not in differ
    }
    assert outside["tracking_error_m"]["max"] > 0  # its plans were tracked, not left out


def test_a_planner_named_module_attribute_runs_the_episodes_of_the_built_in_method(registry, smoke_models, tmp_path):
    folder = str(smoke_models["states"].diffusion_path.parent)
    outside = _evaluate(f"{MODULE}:planner", folder, tmp_path)
    assert outside["method"] == "outside_mppi" and outside["method_source"] == f"{MODULE}:planner"
    _same_episodes(outside, _evaluate("mppi", folder, tmp_path))


def test_an_entry_point_of_an_installed_package_is_a_method(registry, smoke_models, tmp_path, monkeypatch):
    package = tmp_path / "site" / "outside_planner-1.0.dist-info"
    package.mkdir(parents=True)
    (package / "METADATA").write_text("Metadata-Version: 2.1\nName: outside-planner\nVersion: 1.0\n")
    (package / "entry_points.txt").write_text(f"[safediff.methods]\nep_mppi = {MODULE}:entry_planner\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    monkeypatch.setattr(methods, "_ENTRY_POINTS_READ", False)
    assert "ep_mppi" in methods.METHODS and "ep_mppi" in methods.methods_help()
    folder = str(smoke_models["states"].diffusion_path.parent)
    outside = _evaluate("ep_mppi", folder, tmp_path)
    assert outside["method_source"] == f"{MODULE}:entry_planner"
    assert load_method(f"{MODULE}:entry_planner").name == "ep_mppi"  # the same object by reference: the same method
    _same_episodes(outside, _evaluate("mppi", folder, tmp_path))


def test_an_outside_planner_is_a_column_of_reproduces_safety_table(registry, smoke_models, tmp_path):
    name = load_method(f"{MODULE}:planner").name
    config = tiny_reproduction(SHORT, safety_methods=("mppi", name))
    reproduce(config, tmp_path, smoke_models["states"].diffusion_path.parent.parent, progress=False)
    rows = [line.split(" | ") for line in (tmp_path / "safety.md").read_text().splitlines() if "| point_" in line]
    assert [row[1:3] for row in rows] == [
        ["static", "mppi"],
        ["static", "outside_mppi"],
        ["dynamic", "mppi"],
        ["dynamic", "outside_mppi"],
    ]
    # success, collisions, out of bounds, timeouts, timesteps, clearance, tracking, fallback: the same
    assert rows[0][3:11] == rows[1][3:11] and rows[2][3:11] == rows[3][3:11]


def test_reproduce_takes_an_outside_planner_on_its_command_line(registry, smoke_models, tmp_path, monkeypatch):
    monkeypatch.setattr("safediff.reproduce.config.REPRODUCE_PRESETS", {"full": tiny_reproduction(SHORT)})
    command = ["reproduce", "--out", str(tmp_path), "--no-videos", "--methods", f"{MODULE}:planner"]
    checkpoints = str(smoke_models["states"].diffusion_path.parent.parent)
    assert main([*command, "--checkpoints", checkpoints]) == 0
    assert "| outside_mppi |" in (tmp_path / "safety.md").read_text()


def _plain_loop(policy, seed: int, episodes: int, **task) -> list[tuple[str, int, np.ndarray]]:
    """Each episode as a user runs a policy: gymnasium.make, reset(seed=seed + e), step to the end."""
    env = gymnasium.make("safediff/PointMass-Static-v0", **task)
    ended = []
    for e in range(episodes):
        observation, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            observation, _, terminated, truncated, info = env.step(policy(observation))
            done = terminated or truncated
        ended.append((info["outcome"], env.unwrapped.dm_env.task.steps, env.unwrapped.dm_env.physics.robot_state()))
    return ended


@pytest.mark.parametrize("policy", [still, towards_goal])
def test_a_gymnasium_policy_runs_the_episodes_of_a_plain_loop_over_gymnasium_make(policy, monkeypatch):
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    name = methods.register_method(as_method(policy, policy.__name__, "a test")).name
    results = run_episodes(
        Models.none("point_mass"), "static", PlannerConfig(method=name), 4, seed=7, max_steps=40, progress=False
    )
    plain = _plain_loop(policy, 7, 4, max_steps=40)
    assert [(r.outcome, r.steps) for r in results] == [(outcome, steps) for outcome, steps, _ in plain]
    assert len({r.outcome for r in results}) > 1 or policy is still  # the pull reaches some goals, not all


def test_a_policy_that_ignores_its_input_is_that_action_sent_through_the_env(monkeypatch):
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    name = methods.register_method(as_method(GymnasiumPolicy(still), "still", "a test")).name
    (result,) = run_episodes(
        Models.none("point_mass"), "static", PlannerConfig(method=name), 1, seed=3, max_steps=25, trace=True
    )
    env = envs.load("point_mass", "static", task_kwargs={"random": 3, "max_steps": 25})
    env.reset()
    snapshots = [env.physics.snapshot()]
    while not env.step(still(None)).last():
        snapshots.append(env.physics.snapshot())
    snapshots.append(env.physics.snapshot())
    np.testing.assert_array_equal(np.array(result.trace.snapshots), np.array(snapshots))
    assert result.tracking_errors and np.isnan(result.tracking_errors).all()  # a policy plans nothing to track
    assert result.row()["tracking_error_median"] is None


def test_an_outside_method_needs_no_checkpoints(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    monkeypatch.setenv(paths.CHECKPOINTS_VARIABLE, str(tmp_path))  # no checkpoints for the robot
    results = tmp_path / "still.json"
    command = ["evaluate", "--robot", "point_mass", "--method", f"{MODULE}:still", "--episodes", "2"]
    assert main([*command, "--max-steps", "3", "--json", str(results)]) == 0
    summary = json.loads(results.read_text())
    assert summary["checkpoint"] is None and summary["tracking_error_m"] == {"median": None, "max": None}
    assert "point_mass dynamic still" in capsys.readouterr().out


@pytest.mark.parametrize(
    "method, error",
    [
        (f"{MODULE}:wrong_shape", r"act returned shape \(1, 3\); it must return finite actions of shape \(1, 2\)"),
        (f"{MODULE}:nothing_here", "has no attribute 'nothing_here'; it has"),
        ("no_such_module_anywhere:planner", "cannot import module 'no_such_module_anywhere'"),
        (f"{MODULE}:SHORT", "is a int, not a method"),
    ],
)
def test_an_outside_method_that_is_wrong_is_refused_saying_what_is_wrong(method, error, monkeypatch):
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    with pytest.raises((ValueError, TypeError), match=error):
        name = load_method(method).name
        run_episodes(Models.none("point_mass"), "static", PlannerConfig(method=name), 1, max_steps=2, progress=False)


def test_an_entry_point_that_fails_is_skipped_with_a_warning(monkeypatch, tmp_path):
    package = tmp_path / "broken-1.0.dist-info"
    package.mkdir()
    (package / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 1.0\n")
    (package / "entry_points.txt").write_text("[safediff.methods]\nbroken = no_such_module_anywhere:planner\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    monkeypatch.setattr(methods, "_ENTRY_POINTS_READ", False)
    with pytest.warns(MethodWarning, match="entry point 'broken = no_such_module_anywhere:planner'"):
        assert "broken" not in methods.METHODS
    assert "projection" in methods.METHODS
