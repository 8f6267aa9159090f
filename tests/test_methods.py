"""The method registry (`safediff.planning.methods`): a method defined outside the package is
registered as the package's own are and runs through `safediff evaluate` and `reproduce`; an
unknown method, or one whose models are missing, is refused with what to do; the stages' results
are what the planner acts on."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from safediff.cli import main
from safediff.planning import (
    METHODS,
    WITHOUT_DIFFUSION,
    NEEDS_DYNAMICS,
    Method,
    Planner,
    PlannerConfig,
    PlanRecord,
    make_planner,
    methods,
    register_method,
)
from safediff.planning.base import episode_observations
from safediff.planning.step import StageParts, StageResult
from safediff.reproduce.config import SAFETY_METHODS
from safediff.reproduce.driver import reproduce
from helpers import tiny_reproduction

CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False)  # untraced: tracing costs more than these short episodes
SHORT = 4


class CentrePlanner:
    """A planner of its own: the action set's centre whatever it sees, its plan staying where it is."""

    def __init__(self, models, config: PlannerConfig, seeds: list[int]):
        self.robot, self.horizon, self.count = models.robot, models.horizon, len(seeds)
        self.last: PlanRecord | None = None

    def act(self, observations, episodes: list[int] | None = None) -> np.ndarray:
        observations, episodes = episode_observations(self.robot, observations, episodes, self.count)
        states = np.stack([o["state"] for o in observations])
        count = len(states)
        nowhere = np.full((count, 1), np.inf)
        self.last = PlanRecord(
            np.repeat(states[:, None, None], self.horizon, axis=2),
            np.zeros((count, 1)),
            np.zeros(count, dtype=int),
            np.zeros((count, 1), dtype=bool),
            np.zeros(count, dtype=bool),
            nowhere,
            nowhere,
            {"centre": 0.0},
        )
        return np.tile(self.robot.actions.centre, (count, 1))

    def reset(self, episodes: list[int] | None = None) -> None:
        pass


class FlagAndCentre:
    """A safety stage that calls every plan unsafe and starts each with the action set's centre."""

    name = "flag"

    def __init__(self, parts: StageParts):
        centre = torch.as_tensor(parts.robot.actions.centre)
        self.centre = parts.action_normaliser.normalise(centre, "action").float()
        self.given: list[torch.Tensor] = []

    def active(self, level: int) -> bool:
        return level == 0

    def __call__(self, x: torch.Tensor, before: torch.Tensor, step) -> StageResult:
        self.given.append(x)
        return StageResult(
            x, unsafe=torch.ones(step.count, step.batch, dtype=torch.bool), first_actions=self.centre.expand(len(x), -1)
        )


CENTRE = Method("centre", "the action set's centre, whatever it sees", needs=(), planner=CentrePlanner)


@pytest.fixture
def registry(monkeypatch):
    """The registry as the package leaves it, restored after the test: what a test registers stays in it."""
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))


def test_a_method_of_ones_own_is_in_every_list_of_methods_once_registered(registry):
    assert "centre" not in METHODS
    register_method(CENTRE)
    assert METHODS[-1] == "centre" and "centre" in WITHOUT_DIFFUSION and "centre" not in NEEDS_DYNAMICS
    assert "centre" not in SAFETY_METHODS  # reproduce's default: the package's own methods
    assert list(SAFETY_METHODS) == ["diffuser", "projection", "cbf", "feasible", "mppi", "oracle"]  # its columns
    with pytest.raises(ValueError, match="'centre' is registered already"):
        register_method(CENTRE)


def test_a_registered_method_runs_through_safediff_evaluate(registry, smoke_models, tmp_path, capsys):
    register_method(CENTRE)
    results = tmp_path / "centre.json"
    command = ["evaluate", "--robot", "point_mass", "--method", "centre", "--episodes", "2", "--max-steps", str(SHORT)]
    folder = str(smoke_models["states"].diffusion_path.parent)
    assert main([*command, "--models", folder, "--json", str(results)]) == 0
    summary = json.loads(results.read_text())
    assert summary["method"] == summary["settings"]["method"] == "centre" and summary["episodes"] == 2
    assert summary["tracking_error_m"]["max"] == 0.0  # the robot at rest stays where its plan says
    assert "point_mass dynamic centre states" in capsys.readouterr().out


def test_a_registered_method_is_a_column_of_reproduces_safety_table(registry, smoke_models, tmp_path):
    register_method(CENTRE)
    config = tiny_reproduction(SHORT, safety_methods=("diffuser", "centre"))
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    reproduce(config, tmp_path, checkpoints, CONFIG, progress=False)
    rows = [line.split(" | ")[1:3] for line in (tmp_path / "safety.md").read_text().splitlines() if "| point_" in line]
    assert rows == [["static", "diffuser"], ["static", "centre"], ["dynamic", "diffuser"], ["dynamic", "centre"]]
    assert len(list((tmp_path / "runs").glob("point_mass-*-centre-*.json"))) == 2


def test_an_unknown_method_is_refused_naming_the_valid_ones(smoke_models):
    for build in (make_planner, lambda models, config, seeds: Planner(models, config, seeds)):
        with pytest.raises(ValueError, match=r"unknown method 'nope'; valid methods: \['diffuser', .*register_method"):
            build(smoke_models["states"], PlannerConfig(method="nope"), [0])


def test_a_planner_of_its_own_is_not_built_as_the_diffusion_planner(smoke_models):
    """No default branch: the oracle built as the diffusion planner does not quietly become another method."""
    with pytest.raises(ValueError, match="'oracle' is a planner of its own.*make_planner"):
        Planner(smoke_models["states"], PlannerConfig(method="oracle"))


@pytest.mark.parametrize(
    "method, missing, command",
    [
        ("feasible", "dynamics", "safediff train dynamics --robot point_mass"),
        ("mppi", "dynamics", "safediff train dynamics --robot point_mass"),
        ("projection", "inverse_dynamics", "safediff train inverse-dynamics --robot point_mass"),
    ],
)
def test_a_method_whose_models_are_missing_names_the_command_that_trains_them(smoke_models, method, missing, command):
    models = replace(smoke_models["states"], **{missing: None})
    with pytest.raises(ValueError, match=f"method '{method}' needs .*`{command}`"):
        make_planner(models, PlannerConfig(method=method), [0])


def test_a_method_names_its_models_as_train_names_them_and_reads_the_field_spelling_too():
    old = Method(
        "old_spelling",
        "declared before the kinds had one spelling",
        ("diffusion", "value", "inverse_dynamics"),
        stages=lambda parts: [],
    )
    assert old.needs == ("diffusion", "value", "inverse-dynamics") == methods.get_method("projection").needs
    assert "reads diffusion, value, inverse-dynamics, dynamics" in methods.methods_help()


def test_plans_of_states_and_actions_need_no_inverse_dynamics(smoke_models):
    assert smoke_models["states-actions"].inverse_dynamics is None
    make_planner(smoke_models["states-actions"], replace(CONFIG, method="projection"), [0])


@pytest.mark.parametrize(
    "fields, error",
    [
        ({"name": "Centre"}, "lower-case letters"),
        ({"name": "my-method"}, "lower-case letters"),
        ({"planner": None}, "give stages .* or planner"),
        ({"stages": lambda parts: []}, "give stages .* or planner"),
        ({"needs": ("weights",)}, "unknown models \\['weights'\\]"),
        ({"settings": "own"}, "its settings are one of PlannerConfig's"),
    ],
)
def test_a_method_declared_wrongly_says_what_is_wrong(fields, error):
    with pytest.raises(ValueError, match=error):
        replace(CENTRE, **fields)


def test_a_method_of_the_diffusion_planner_says_it_reads_its_models():
    with pytest.raises(ValueError, match="reads the diffusion and value models"):
        Method("flagging", "flags", ("dynamics",), stages=lambda parts: [])


def test_the_planner_acts_on_what_its_stages_found(registry, smoke_models):
    """A stage after the projection says every plan is unsafe and starts with the action set's
    centre: the planner executes that action, reports the fallback, and the stage was handed the
    projection's plans."""
    stages: list[FlagAndCentre] = []

    def projection_then_flag(parts: StageParts) -> list:
        stages.append(FlagAndCentre(parts))
        return [parts.projection, stages[-1]]

    register_method(Method("flagged", "flags every plan", methods.DIFFUSION_PLANNER, stages=projection_then_flag))
    models = smoke_models["states"]
    planner = make_planner(models, replace(CONFIG, method="flagged"), [0, 1])
    reference = make_planner(models, replace(CONFIG, method="projection"), [0, 1])
    env_observation = _observation(models.robot.name)
    actions = planner.act([env_observation, env_observation])
    np.testing.assert_allclose(actions, np.tile(models.robot.actions.centre, (2, 1)), atol=1e-6)
    assert planner.last.unsafe.all() and planner.last.fallback.all()
    reference.act([env_observation, env_observation])
    np.testing.assert_array_equal(planner.last.plans, reference.last.plans)  # the stage moved nothing
    assert len(stages[0].given) == 1  # at level 0 alone, its `active`


def _observation(robot: str) -> dict:
    from safediff.evaluation.episodes import episode_environment

    return episode_environment(robot, "dynamic", 0).reset().observation


def test_a_later_stages_word_stands_and_its_silence_keeps_the_earlier_word():
    plans, later_plans = torch.zeros(2, 3, 4), torch.ones(2, 3, 4)
    unsafe, safe_steps = torch.tensor([[True, False]]), torch.tensor([[1, 2]])
    combined = StageResult(plans, unsafe, safe_steps).then(StageResult(later_plans, ~unsafe))
    assert combined.plans is later_plans and combined.unsafe.tolist() == [[False, True]]
    assert combined.safe_steps is safe_steps and combined.first_actions is None
