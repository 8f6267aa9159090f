"""The tables of a reproduction, in Markdown: Table III beside the paper's numbers, the safety table
of every method, the stress table (harder scenarios) and the robustness table (model mismatch),
each success rate with its 95 % Wilson interval."""

from __future__ import annotations


import numpy as np

import envs
from safediff.reproduce.paper import PAPER_TABLE_III

from safediff.reproduce.config import ReproduceConfig, TRAJECTORY_LABELS
from safediff.reproduce.cache import Request, Reproduction
from safediff.planning import PlannerConfig


SELECTION_LABELS = {
    "value": "the safe plan of highest value (the paper's selection)",
    "unmoved": "selection unmoved: of the safe plans, those the projection left in place (ours)",
}
RANKED_LABELS = {  # the same where the plans are not ranked by value (`PlannerConfig.ranking`)
    "value": "the safe plan ranked first",
    "unmoved": "selection unmoved: of the safe plans the projection left in place, the one ranked first (ours)",
}


def selection_label(selection: str, planner: PlannerConfig) -> str:
    return (SELECTION_LABELS if planner.ranking == "value" else RANKED_LABELS)[selection]


def beyond_the_paper(planner: PlannerConfig) -> str:
    """The settings a header names where they leave the paper's planner (none by default: the tables
    of the paper's robots read as they always have)."""
    notes = [
        *([f"plans ranked by {planner.ranking}, not by the value model"] if planner.ranking != "value" else []),
        *(
            [f"{planner.warm_from_chosen} plans of each step warm-started from the executed one"]
            if planner.warm_from_chosen
            else []
        ),
        *([f"{planner.feasible.escape_samples} escape samples (feasible)"] if planner.feasible.escape_samples else []),
        *(
            ["no safe plan: ranked by the steps out of contact first (feasible)"]
            if planner.feasible.contact_fallback
            else []
        ),
        *(
            [f"obstacles around the goal {planner.goal_obstacles} in the cost-to-go"]
            if planner.goal_obstacles != "dropped"
            else []
        ),
        *(["the oracle's cost-to-go kept out of the arena's margin"] if planner.oracle.field_edge else []),
        *(["guided by the cost-to-go, not by the value model"] if planner.guide_by != "value" else []),
        # where the configuration asks for it: feasible's own default is not named, as its sampler is not
        *(["the models aimed at the waypoint in sight on the way to the goal"] if planner.aim == "waypoint" else []),
    ]
    return f" Beyond the paper's planner: {'; '.join(notes)}." if notes else ""


def wilson(successes: int, episodes: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate: sound at 0 and 1 and for few episodes."""
    rate = successes / episodes
    centre = (rate + z**2 / (2 * episodes)) / (1 + z**2 / episodes)
    half = z / (1 + z**2 / episodes) * np.sqrt(rate * (1 - rate) / episodes + z**2 / (4 * episodes**2))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def success_interval(result: dict) -> tuple[float, float]:
    """The Wilson interval of a cell's success rate."""
    return wilson(round(result["success_rate"] * result["episodes"]), result["episodes"])


def success_with_interval(result: dict) -> str:
    low, high = success_interval(result)
    return f"{result['success_rate']:.2f} [{low:.2f}, {high:.2f}]"


def table_iii_requests(config: ReproduceConfig, selection: str = "value") -> list[Request]:
    return [
        Request(robot, scenario, trajectory=kind, episodes=config.episodes, planner=(("selection", selection),))
        for robot in config.robots
        for kind in config.trajectories
        for scenario in ("empty", "dynamic")
    ]


def table_iii(reproduction: Reproduction, config: ReproduceConfig, selection: str = "value") -> str:
    """One row per robot, trajectory kind and scenario; the paper's numbers beside ours where the
    paper has the robot. `selection` "value" is the paper's planner; "unmoved" ours (PlannerConfig)."""
    rows_in_paper = [(robot, kind) in PAPER_TABLE_III for robot in config.robots for kind in config.trajectories]
    with_paper, all_in_paper = any(rows_in_paper), all(rows_in_paper)
    paper = " paper |" if with_paper else ""
    rows = [
        f"Table III ({config.label(config.episodes)}); projection, B {reproduction.planner.batch}, s "
        f"{reproduction.planner.scale:g}, "
        f"warm start {reproduction.planner.warm_start}, {reproduction.planner.guide_steps} guide steps, "
        + selection_label(selection, reproduction.planner)
        + "."
        + beyond_the_paper(reproduction.planner)
        + (" Paper numbers from its Table III." if with_paper else "")
        + (" -: the paper has no such robot or kind." if with_paper and not all_in_paper else ""),
        "",
        "Success rates with their 95 % Wilson interval.",
        "",
        f"| robot | kind | scenario | success [95 % CI] |{paper} timesteps |{paper} collisions | out of bounds | "
        "timeouts |",
        "|" + " --- |" * (8 + 2 * with_paper),
    ]
    requests = table_iii_requests(config, selection)
    for request, result in zip(requests, reproduction.cells(requests)):
        reference = PAPER_TABLE_III.get((request.robot, request.trajectory), {}).get(request.scenario)
        success, steps = (f" {reference[0]:.2f} |", f" {reference[1]:.1f} |") if reference else (" - |", " - |")
        rows.append(
            f"| {request.robot} | {TRAJECTORY_LABELS[request.trajectory]} | {request.scenario} | "
            f"{success_with_interval(result)} |{success if with_paper else ''} {result['mean_timesteps']:.1f} |"
            f"{steps if with_paper else ''} {result['collisions']} | {result['out_of_bounds']} | {result['timeouts']} |"
        )
    return "\n".join(rows) + "\n"


def safety_requests(config: ReproduceConfig) -> list[Request]:
    """Every method, then the projection with each further selection (when the table has it)."""
    selections = config.selections if "projection" in config.safety_methods else ()
    return [
        request
        for robot in config.robots
        for scenario in ("static", "dynamic")
        for request in (
            *(Request(robot, scenario, method=method, episodes=config.episodes) for method in config.safety_methods),
            *(
                Request(robot, scenario, episodes=config.episodes, planner=(("selection", selection),))
                for selection in selections
            ),
        )
    ]


def _method_label(request: Request) -> str:
    selection = dict(request.planner).get("selection", "value")
    return request.method if selection == "value" else f"{request.method}, {selection}"


SAFETY_COLUMNS = (
    "| robot | scenario | method | success [95 % CI] | collisions | out of bounds | timeouts | timesteps | "
    "clearance m | tracking mm | fallback steps | latency ms |",
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
)
SAFETY_LEGEND = (
    "clearance: the smallest distance of the robot's body to an obstacle over every physics substep of every "
    "episode (negative: contact);",
    "tracking: the median distance between the position reached and the chosen plan's next one; fallback: control "
    "steps at which no plan was safe;",
    "latency: the median wall time of one planning call, which plans all running episodes together (the "
    "evaluation's batching; per-episode latency is in benchmarks/planning_latency.py);",
    "-: the cell was evaluated before that metric was recorded.",
)


def _safety_rows(reproduction: Reproduction, requests: list[Request]) -> list[str]:
    """One row per cell: what the safety and stress tables show of it."""
    rows = []
    for request, r in zip(requests, reproduction.cells(requests)):
        # A cell evaluated before a metric existed lacks it: shown as "-", never invented.
        clearance = "-" if r.get("min_clearance_substeps") is None else f"{r['min_clearance_substeps']:.3f}"
        tracked = r.get("tracking_error_m", {}).get("median")
        tracking = "-" if tracked is None else f"{tracked * 1e3:.1f}"
        rows.append(
            f"| {request.robot} | {request.scenario} | {_method_label(request)} | {success_with_interval(r)} | "
            f"{r['collisions']} | {r['out_of_bounds']} | {r['timeouts']} | {r['mean_timesteps']:.1f} "
            f"| {clearance} | {tracking} | {r.get('fallback_steps', '-')} | {r['latency_ms']['median']:.0f} |"
        )
    return rows


def safety_table(reproduction: Reproduction, config: ReproduceConfig) -> str:
    """Every method on both robots, static and dynamic, w/ ID: the safety the robot really gets."""
    rows = [
        f"Safety ({config.label(config.episodes)}), w/ ID, B {reproduction.planner.batch}, s "
        f"{reproduction.planner.scale:g}.{beyond_the_paper(reproduction.planner)} Success rates with their 95 % "
        "Wilson interval;",
        *SAFETY_LEGEND,
        "",
        *SAFETY_COLUMNS,
    ]
    return "\n".join([*rows, *_safety_rows(reproduction, safety_requests(config))]) + "\n"


def stress_requests(config: ReproduceConfig) -> list[Request]:
    """Every safety method on every stress scenario, for every robot."""
    episodes = config.stress_episodes or config.episodes
    return [
        Request(robot, scenario, method=method, episodes=episodes)
        for robot in config.robots
        for scenario in config.stress_scenarios
        for method in config.safety_methods
    ]


def stress_table(reproduction: Reproduction, config: ReproduceConfig) -> str:
    """The safety table's methods on scenarios harder than the paper's (docs/benchmark.md, "Scenarios")."""
    rules = "; ".join(f"{name}: {envs.SCENARIOS[name].summary()}" for name in config.stress_scenarios)
    rows = [
        f"Stress ({config.label(config.stress_episodes or config.episodes)}), w/ ID, B {reproduction.planner.batch}, "
        f"s {reproduction.planner.scale:g}: every method on scenarios harder than the paper's ({rules})."
        + beyond_the_paper(reproduction.planner),
        "Success rates with their 95 % Wilson interval;",
        *SAFETY_LEGEND,
        "",
        *SAFETY_COLUMNS,
    ]
    return "\n".join([*rows, *_safety_rows(reproduction, stress_requests(config))]) + "\n"


ROBUSTNESS_SCENARIO = "dynamic"


def _condition(text: str) -> tuple[tuple[str, float], ...]:
    return tuple(sorted(envs.Perturbation.parse(text.split()).describe().items()))


def robustness_requests(config: ReproduceConfig) -> list[Request]:
    """Each robustness method on the dynamic scenario, nominal first, then under each perturbation."""
    episodes = config.robustness_episodes or config.episodes
    if not config.perturbations:
        return []
    return [
        Request(robot, ROBUSTNESS_SCENARIO, method=method, episodes=episodes, perturb=perturb)
        for robot in config.robots
        for method in config.methods_of_robustness
        for perturb in ((), *map(_condition, config.perturbations))
    ]


def robustness_table(reproduction: Reproduction, config: ReproduceConfig) -> str:
    """Success and collisions of each method as the simulated robot departs from the one its models
    learned, with the largest drop in success: how gracefully each degrades."""
    episodes = config.robustness_episodes or config.episodes
    conditions = list(config.perturbations)
    low, high = wilson(episodes / 2, episodes)
    rows = [
        f"Robustness to model mismatch ({config.label(episodes)}), the {ROBUSTNESS_SCENARIO} scenario, w/ ID, B "
        f"{reproduction.planner.batch}, s {reproduction.planner.scale:g}: the simulated robot perturbed, the "
        "planner's models (and the oracle's MuJoCo model) not." + beyond_the_paper(reproduction.planner),
        "mass: factor on the robot's mass and inertia; gain: on its actuators' force; damping: on its joints' damping; "
        "delay: control steps between a command and its action; noise: standard deviation added to the observed "
        "state.",
        f"Each entry: success rate (collisions). With {episodes} episodes a success rate of 0.50 has the 95 % "
        f"interval [{low:.2f}, {high:.2f}]; worst drop: nominal success minus the lowest under a perturbation.",
        "",
        "| robot | method | nominal | " + " | ".join(conditions) + " | worst drop |",
        "| --- | --- | --- | " + " | ".join("---" for _ in conditions) + " | --- |",
    ]
    requests = robustness_requests(config)
    results = reproduction.cells(requests)
    per_row = len(conditions) + 1
    for start in range(0, len(requests), per_row):
        request, row = requests[start], results[start : start + per_row]
        entries = [f"{r['success_rate']:.2f} ({r['collisions']})" for r in row]
        drop = row[0]["success_rate"] - min(r["success_rate"] for r in row[1:])
        rows.append(f"| {request.robot} | {request.method} | " + " | ".join(entries) + f" | {drop:+.2f} |")
    return "\n".join(rows) + "\n"


def _layouts(config: ReproduceConfig) -> list[envs.Layout]:
    """The layouts file's layouts as read for the first robot (each robot's cells check them for it)."""
    return envs.load_layouts(config.layouts, envs.robot_spec(config.robots[0]).arena)


def layouts_requests(config: ReproduceConfig) -> list[Request]:
    """Every safety method on every robot, episode e on layout e of the file, named after the scenario
    whose kinds of obstacle the layouts hold: dynamic where one moves, else static."""
    if config.layouts is None:
        return []
    layouts = _layouts(config)
    scenario = "dynamic" if any(layout.obstacles.moving.any() for layout in layouts) else "static"
    return [
        Request(robot, scenario, method=method, episodes=len(layouts), layouts=config.layouts)
        for robot in config.robots
        for method in config.safety_methods
    ]


def layouts_table(reproduction: Reproduction, config: ReproduceConfig) -> str:
    """The safety table's methods on a fixed set of layouts (`--layouts`)."""
    requests = layouts_requests(config)
    rows = [
        f"Your layouts: every method on the {requests[0].episodes} layouts of {config.layouts} (episode e on layout "
        f"e, named {requests[0].scenario}), w/ ID, B {reproduction.planner.batch}, s {reproduction.planner.scale:g}.",
        "Success rates with their 95 % Wilson interval;",
        *SAFETY_LEGEND,
        "",
        *SAFETY_COLUMNS,
    ]
    return "\n".join([*rows, *_safety_rows(reproduction, requests)]) + "\n"
