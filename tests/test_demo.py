"""The demo and its videos: the seed it shows, the bounded search, captions, and videos drawn from
the evaluated episodes themselves."""

import numpy as np
import pytest

import envs
from envs.render import Polyline
from envs.video import caption, read, record_episode, replay_episode
from safediff.evaluation.config import DemoConfig
from safediff.evaluation.demo import demo, showcase
from safediff.evaluation.episodes import EpisodeResult, run_episodes
from safediff.planning import MPCSettings, PlannerConfig
from safediff.evaluation.videos import record, trace_frames

# Untraced: tracing costs more than these short episodes.
CONFIG = PlannerConfig(batch=2, warm_start=2, trace=False, mpc=MPCSettings(samples=32, mpc_iterations=1))
SHORT = 8  # control steps


def _episode(seed: int, outcome: str) -> EpisodeResult:
    return EpisodeResult(seed, outcome, 10, np.inf, np.inf, 0, [0.0], [0.0], [1])


def _results(**outcomes: str) -> dict[str, list[EpisodeResult]]:
    """Per method, a string of outcome letters, one per seed from 0: s success, c collision, t timeout."""
    names = {"s": "success", "c": "collision", "t": "timeout"}
    return {m: [_episode(seed, names[o]) for seed, o in enumerate(letters)] for m, letters in outcomes.items()}


def test_the_seed_shown_is_where_the_safest_method_succeeds_and_most_others_fail():
    results = _results(feasible="tscsss", projection="sssccs", diffuser="scscct")
    chosen = showcase(results, ("feasible", "projection", "diffuser"))
    assert chosen.seed == 3  # seeds 1, 3 and 4 qualify; 3 and 4 have two failures, 3 comes first
    assert chosen.outcomes == {"feasible": "success", "projection": "collision", "diffuser": "collision"}


def test_without_such_a_seed_the_first_where_outcomes_differ_is_shown_and_none_when_all_agree():
    methods = ("feasible", "projection")
    assert showcase(_results(feasible="ttc", projection="tsc"), methods).seed == 1
    assert showcase(_results(feasible="sct", projection="sct"), methods) is None


def test_the_demo_searches_in_rounds_up_to_its_bound_and_says_when_no_seed_differs(smoke_models, tmp_path, monkeypatch):
    monkeypatch.setattr("safediff.evaluation.demo.showcase", lambda results, methods: None)
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    config = DemoConfig(episodes=2, search=3, robots=("point_mass",), max_steps=SHORT, width=96, height=72, gif=False)
    table, lines, written = demo(config, tmp_path, checkpoints, CONFIG)
    assert "no seed of seeds 0-2 where the methods end differently; showing the first" in lines[0]
    assert [p.name for p in written] == ["demo_point_mass_seed0.mp4"]
    for method in config.methods:  # every method, with what it is
        assert f"| point_mass | {method} | " in table
    assert "the Diffuser baseline" in table and "the paper's" in table


def test_the_demo_video_shows_every_method_side_by_side_on_the_chosen_seed(smoke_models, tmp_path):
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    config = DemoConfig(episodes=2, search=2, robots=("point_mass",), max_steps=SHORT, width=96, height=72)
    table, lines, written = demo(config, tmp_path, checkpoints, CONFIG)
    assert [p.suffix for p in written] == [".mp4", ".gif"]
    assert read(written[0]).shape[1:] == (72, 3 * 96 + 2 * 8, 3)
    assert "feasible" in lines[0] and "projection" in lines[0] and "diffuser" in lines[0]


def test_a_caption_is_drawn_on_a_dark_band_and_says_what_it_was_given():
    frame = np.full((120, 160, 3), 230, dtype=np.uint8)
    one, other = caption(frame, "feasible | seed 3 | step 1"), caption(frame, "feasible | seed 3 | step 2")
    band = one[:8]
    assert band.mean() < 120 and band.max() > 200  # dark band, light text
    assert not np.array_equal(one[:12], other[:12]) and np.array_equal(one[40:], frame[40:])


def test_snapshots_draw_an_episode_again_exactly_as_it_was_rendered_live():
    env = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 3})
    snapshots = []

    def policy(observation):
        snapshots.append(env.physics.snapshot())  # the state of the frame about to be drawn
        return env.task.robot.actions.high

    overlay = [Polyline(np.array([[0.0, 0.0], [1.0, 1.0]]), (0, 0, 1, 1), 3.0)]
    live, _ = record_episode(env, policy, 96, 72, max_steps=SHORT, overlays=lambda: overlay, progress=False)
    snapshots.append(env.physics.snapshot())
    again = envs.load("quadrotor2d", "dynamic", task_kwargs={"random": 3})
    drawn = replay_episode(again, snapshots, 96, 72, [overlay] * len(snapshots), progress=False)
    assert len(drawn) == len(live) and all(np.array_equal(a, b) for a, b in zip(drawn, live))


def test_a_traced_episode_is_drawn_as_the_episode_recorded_alone(smoke_models):
    models = smoke_models["states"]
    config = PlannerConfig(batch=16, warm_start=2)  # B 16: batched and single episodes agree (test_evaluation)
    batched = run_episodes(models, "dynamic", config, episodes=2, seed=5, max_steps=SHORT, progress=False, trace=True)
    episode = batched[1]
    captioned = trace_frames("point_mass", "dynamic", episode, "projection", 96, 72, SHORT, progress=False)
    alone, outcome = record(models, config, "dynamic", episode.seed, 96, 72, max_steps=SHORT)  # captioned too
    assert len(captioned) == len(alone) == episode.steps + 1 and outcome.value == episode.outcome
    # The same states and plans; a plan's last bits may differ with the batch's shape (and so a pixel at a
    # line's edge), so nearly every pixel, not every one, is asked to agree.
    same = np.mean([np.all(a == b, axis=-1).mean() for a, b in zip(captioned, alone)])
    assert same > 0.995


def test_an_episode_run_without_a_trace_has_no_video(smoke_models):
    (episode,) = run_episodes(smoke_models["states"], "dynamic", CONFIG, episodes=1, max_steps=2, progress=False)
    with pytest.raises(ValueError, match="without trace=True"):
        trace_frames("point_mass", "dynamic", episode, "projection", progress=False)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"episodes": 0}, "episodes must be at least 1"),
        ({"search": 1, "episodes": 2}, "search must be at least episodes"),
        ({"methods": ("feasible",)}, "two or more different methods"),
        ({"methods": ("feasible", "nope")}, "unknown method 'nope'"),
    ],
)
def test_bad_demo_settings_are_refused_before_any_episode(changes, message, tmp_path, monkeypatch):
    monkeypatch.setattr("safediff.evaluation.demo.run_episodes", lambda *a, **k: pytest.fail("an episode ran"))
    with pytest.raises(ValueError, match=message):
        demo(DemoConfig(**changes), tmp_path, tmp_path)
