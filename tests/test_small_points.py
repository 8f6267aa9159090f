"""The smaller points of issue 19: the layout/scenario rule, one meaning of --checkpoints, the
quadrotor's attitude in frames, Wilson error bars on the figures, rounded printing, --version."""

import importlib.metadata
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.container import BarContainer

import envs
import safediff
from envs import Layout, Obstacle, ObstacleSchedule, Scenario, quadrotor2d, scene
from envs.navigation import make_environment
from envs.render import Renderer
from envs.robot import RobotSpec
from safediff import paths, reproduce
from safediff.cli import main

MOVING_BOX = Obstacle.box((-2.0, 0.0), (0.2, 0.4), velocity=(1.0, 0.0))
STILL_CIRCLE = Obstacle.circle((1.0, 1.0), 0.3)


def _layout(*obstacles: Obstacle) -> Layout:
    return Layout(ObstacleSchedule(obstacles), start=(0.0, -3.0), goal=(3.0, 3.0))


# --- a layout decides the obstacles, of the kinds its scenario has ----------------------------


@pytest.mark.parametrize(
    "scenario, obstacles, message",
    [
        ("static", (STILL_CIRCLE, MOVING_BOX), r"obstacle 1 .*moves, but scenario 'static' has no moving.*dynamic"),
        ("empty", (MOVING_BOX,), r"obstacle 0 .*moves, but scenario 'empty' has no moving.*--scenario dynamic"),
        ("empty", (STILL_CIRCLE,), r"obstacle 0 .*scenario 'empty', which has no obstacles.*--scenario static"),
    ],
)
def test_a_layout_may_not_hold_obstacles_its_scenario_never_draws(scenario, obstacles, message):
    with pytest.raises(ValueError, match=message):
        envs.load("point_mass", scenario, task_kwargs={"layout": _layout(*obstacles)})


def test_a_layout_decides_the_obstacles_where_its_scenario_has_them():
    for scenario, obstacles in (("static", (STILL_CIRCLE,)), ("dynamic", (STILL_CIRCLE, MOVING_BOX)), ("empty", ())):
        observation = envs.load("point_mass", scenario, task_kwargs={"layout": _layout(*obstacles)}).reset().observation
        assert observation["obstacle_mask"].sum() == len(obstacles)  # not the scenario's 10 or 14


def test_the_rule_reads_the_scenarios_counts_not_its_name():
    only_moving = Scenario("patrol", moving_circles=1)
    _layout(MOVING_BOX).check_scenario(only_moving)
    with pytest.raises(ValueError, match="scenario 'calm' has no moving"):
        _layout(MOVING_BOX).check_scenario(Scenario("calm", static_boxes=1))


def test_the_video_command_refuses_a_moving_layout_in_a_static_scenario(tmp_path, capsys):
    path = tmp_path / "layout.json"
    _layout(MOVING_BOX).save(path)
    out = tmp_path / "v.mp4"
    code = main(["video", "--scenario", "static", "--layout", str(path), "--out", str(out), "--steps", "2"])
    assert code != 0 and not out.exists()
    assert "--scenario dynamic" in capsys.readouterr().err
    assert json.loads(path.read_text())["obstacles"][0]["velocity"] == [1.0, 0.0]


# --- --checkpoints is a folder of robot folders everywhere; --models is one robot's --------------


def test_evaluate_reads_a_folder_of_robot_folders_from_checkpoints(smoke_models, tmp_path, capsys):
    root = smoke_models["states"].diffusion_path.parent.parent
    out = tmp_path / "result.json"
    command = ["evaluate", "--robot", "point_mass", "--episodes", "1", "--max-steps", "2", "--json", str(out)]
    assert main([*command, "--checkpoints", str(root)]) == 0
    assert json.loads(out.read_text())["episodes"] == 1


def test_one_robots_folder_as_checkpoints_is_refused_with_the_new_spelling(smoke_models, monkeypatch, capsys):
    monkeypatch.setattr("safediff.evaluate.evaluate", lambda *a, **k: pytest.fail("evaluate ran"))
    folder = smoke_models["states"].diffusion_path.parent
    assert main(["evaluate", "--robot", "point_mass", "--checkpoints", str(folder)]) == 2
    assert (
        f"{folder} is one robot's checkpoint folder; pass --models {folder} "
        "(--checkpoints is a folder with one folder per robot)"
    ) in capsys.readouterr().err
    with pytest.raises(
        ValueError, match=f"one robot's checkpoint folder; pass the folder that holds it.*{folder.parent}"
    ):
        paths.checkpoint_root(folder)  # demo and reproduce
    monkeypatch.setenv(paths.CHECKPOINTS_VARIABLE, str(folder))
    with pytest.raises(ValueError, match=f"set \\${paths.CHECKPOINTS_VARIABLE} to the folder that holds it"):
        paths.checkpoint_root()


def test_evaluate_takes_models_or_checkpoints_not_both(smoke_models, capsys):
    folder = smoke_models["states"].diffusion_path.parent
    with pytest.raises(SystemExit):
        main(["evaluate", "--robot", "point_mass", "--models", str(folder), "--checkpoints", str(folder.parent)])
    assert "not allowed with argument" in capsys.readouterr().err


# --- the quadrotor's picture shows its pitch and changes no physics ------------------------------


def _bare_quadrotor(tmp_path: Path) -> RobotSpec:
    """The quadrotor with its MJCF less the drawn-only geoms: the robot as it was before its picture."""
    spec = envs.ROBOTS["quadrotor2d"]
    folder = tmp_path / "quadrotor2d"
    shutil.copytree(Path(spec.scene).parent, folder)
    robot = folder / "quadrotor2d.xml"
    lines = robot.read_text().splitlines(keepends=True)
    robot.write_text("".join(line for line in lines if f'group="{scene.VISUAL_GROUP}"' not in line))
    return replace(spec, scene=folder / "scene.xml")


def _episode(spec: RobotSpec) -> tuple[list, list, str]:
    """Falling at low thrust while turning onto a wide box: every substep's joints, contacts, outcome."""
    layout = Layout(ObstacleSchedule([Obstacle.box((0.0, -1.5), (3.0, 0.3))]), start=(0.0, 0.0), goal=(4.0, 4.0))
    env = make_environment(spec, "static", layout=layout, random=0)
    env.reset()
    random, low, high = np.random.RandomState(0), *spec.action_bounds
    states, contacts = [], []
    for _ in range(200):
        time_step = env.step(random.uniform(low, [low[0] * 1.05, high[1]]))
        states.append(env.physics.data.qpos.copy())
        contacts.append([(c.geom1, c.geom2, *c.pos) for c in env.physics.data.contact])
        if time_step.last():
            break
    return states, contacts, env.task.outcome.value


def test_the_quadrotors_picture_changes_neither_its_dynamics_nor_its_contacts(tmp_path):
    pictured, bare = envs.ROBOTS["quadrotor2d"], _bare_quadrotor(tmp_path)
    models = [scene.build_model(spec) for spec in (pictured, bare)]
    assert models[0].ngeom == models[1].ngeom + 6 and scene.drawn_geoms(models[0]).sum() == 6
    for name in ("body_mass", "body_inertia", "body_ipos"):
        np.testing.assert_array_equal(getattr(models[0], name), getattr(models[1], name))
    assert scene.bounding_radius(models[0], pictured.plane) == scene.bounding_radius(models[1], bare.plane)
    assert pictured.radius == quadrotor2d.ARM  # checked against the MJCF at registration
    (states, contacts, outcome), (bare_states, bare_contacts, bare_outcome) = _episode(pictured), _episode(bare)
    assert outcome == bare_outcome == "collision" and len(states) == len(bare_states) > 10
    np.testing.assert_array_equal(states, bare_states)
    assert [len(c) for c in contacts] == [len(c) for c in bare_contacts] and contacts[-1]
    assert [c[2:] for c in contacts[-1]] == [c[2:] for c in bare_contacts[-1]]  # where the robot touches


def _robot_pixels(pitch: float) -> np.ndarray:
    """Where a 480x360 frame of the quadrotor at the arena's centre, pitched by `pitch`, differs
    from one without it (moved to a corner): the pixel coordinates (row, column) of the robot."""
    env = envs.load(
        "quadrotor2d", "empty", task_kwargs={"layout": Layout(ObstacleSchedule([]), (0.0, 0.0), (4.0, 4.0))}
    )
    env.reset()
    frames = []
    with Renderer(env.physics, 480, 360) as renderer:
        for position in ((0.0, 0.0), (-4.0, -4.0)):
            state = env.physics.robot_state()
            state[[0, 2, 4, 5]] = *position, np.sin(pitch), np.cos(pitch)
            env.physics.set_robot_state(state)
            env.physics.forward()
            frames.append(renderer.render().astype(int))
    changed = np.abs(frames[0] - frames[1]).sum(-1) > 30
    rows, columns = np.nonzero(changed[130:230, 190:290])  # 50 px (1.5 m) around the centre
    return np.stack([rows, columns], axis=1)


@pytest.mark.parametrize("pitch", [0.0, 0.6, -1.0])
def test_the_quadrotors_pitch_shows_in_its_frame(pitch):
    """The robot's pixels form a bar (its arm) along its pitch, not a disc."""
    pixels = _robot_pixels(pitch)
    assert len(pixels) > 50
    values, vectors = np.linalg.eigh(np.cov(pixels.T))
    assert values[1] > 4 * values[0]
    row, column = vectors[:, 1]
    drawn = np.arctan2(-row, column)  # rows grow downwards
    assert abs(np.angle(np.exp(2j * (drawn - pitch)))) / 2 < 0.15  # a bar has no head: modulo pi


# --- the figures show the Wilson intervals of their success rates --------------------------------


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
    monkeypatch.setattr(reproduce.figures, "save", lambda figure, path: figures.append(figure) or path)
    yield figures
    for figure in figures:
        reproduce.figures.pyplot().close(figure)


CONFIG = reproduce.ReproduceConfig("test", episodes=20, sweep_episodes=20, robots=("point_mass",), scales=(1, 10))


def test_figure_2_has_the_wilson_interval_of_each_success_rate_as_error_bars(drawn, tmp_path):
    reproduce.figure_2(_Cells(0.85, 20), CONFIG, tmp_path / "fig2.png")
    collisions, success = drawn[0].axes[:2]
    low, high = reproduce.wilson(17, 20)
    bars = [c for c in success.containers if isinstance(c, BarContainer)]
    assert len(bars) == 2  # Diffuser, projection
    for method in bars:
        segments = method.errorbar.lines[2][0].get_segments()
        np.testing.assert_allclose([(s[0][1], s[1][1]) for s in segments], [(low, high)] * 2)  # static, dynamic
    assert all(c.errorbar is None for c in collisions.containers if isinstance(c, BarContainer))


def test_figure_1_gives_every_success_rate_its_wilson_interval(drawn, tmp_path):
    reproduce.figure_1(_Cells(0.85, 20), replace(CONFIG, sweep_robots=("point_mass",)), tmp_path / "fig1.png")
    texts = [text.get_text() for text in drawn[0].axes[0].texts]
    low, high = reproduce.wilson(17, 20)
    assert texts.count(f"[{low:.2f}, {high:.2f}]") == len(CONFIG.scales) * len(CONFIG.batches)


# --- printed numbers are rounded; the JSON keeps them whole -------------------------------------


def test_evaluate_prints_rounded_numbers_and_writes_every_digit(smoke_models, tmp_path, monkeypatch, capsys):
    summary = {"success_rate": 1 / 3, "episodes": 3, "mean_timesteps": 70 / 3, "per_episode": []}
    summary |= {"collisions": 1, "out_of_bounds": 0, "timeouts": 1}
    monkeypatch.setattr("safediff.evaluate.evaluate", lambda *a, **k: summary)
    out = tmp_path / "result.json"
    folder = str(smoke_models["states"].diffusion_path.parent)
    assert main(["evaluate", "--robot", "point_mass", "--models", folder, "--episodes", "3", "--json", str(out)]) == 0
    low, high = reproduce.wilson(1, 3)
    assert (
        f"point_mass dynamic projection states: success_rate 0.33 [{low:.2f}, {high:.2f}] (95 % CI), "
        "mean_timesteps 23.3, collisions 1, out_of_bounds 0, timeouts 1\n"
    ) in capsys.readouterr().out
    assert json.loads(out.read_text())["success_rate"] == 1 / 3


# --- safediff --version, from the one place the version is written ------------------------------


def test_version_prints_the_packages_version_kept_in_one_place(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["--version"])
    assert exit.value.code == 0
    assert capsys.readouterr().out == f"safediff {safediff.__version__}\n"
    assert importlib.metadata.version("safediff") == safediff.__version__  # what pip installed
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert "version" not in project["project"] and project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "safediff.__version__"}
