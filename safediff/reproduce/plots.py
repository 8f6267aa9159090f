"""The figures of a reproduction: Fig. 1 (success and timesteps over guidance scale and batch size)
and Fig. 2 (Diffuser against projection), with Wilson intervals on the success rates, and the
robustness heat map (success under model mismatch)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safediff import figures

from safediff.reproduce.config import ReproduceConfig
from safediff.reproduce.cache import Request, Reproduction
from safediff.reproduce.tables import robustness_requests, success_interval

FIGURE_2_METHODS = ("diffuser", "projection")
FIGURE_2_SCENARIOS = ("static", "dynamic")


def sweep_robots(config: ReproduceConfig) -> tuple[str, ...]:
    return config.robots if config.sweep_robots is None else config.sweep_robots


def figure_1_requests(config: ReproduceConfig, robot: str) -> list[Request]:
    """The s x B grid of one robot, batch-major (a row per batch size)."""
    return [
        Request(robot, "empty", episodes=config.sweep_episodes, planner=(("scale", s), ("batch", b)))
        for b in config.batches
        for s in config.scales
    ]


def figure_1(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Heat maps of success and mean timesteps over s x B, one row per robot; each success rate
    with its 95 % Wilson interval below it (a heat map's error bar: few episodes per cell)."""
    pyplot = figures.pyplot()
    robots = sweep_robots(config)
    figure, axes = pyplot.subplots(len(robots), 2, figsize=(10, 4 * len(robots)), squeeze=False)
    for row, robot in zip(axes, robots):
        cells = reproduction.cells(figure_1_requests(config, robot))
        shape = (len(config.batches), len(config.scales))
        for axis, metric, colours, fmt in (
            (row[0], "success_rate", "viridis", "{:.2f}"),
            (row[1], "mean_timesteps", "viridis_r", "{:.0f}"),
        ):
            values = np.array([cell[metric] for cell in cells]).reshape(shape)
            image = axis.imshow(values, cmap=colours, origin="lower", aspect="auto")
            for (i, j), value in np.ndenumerate(values):
                lines = [(fmt.format(value), 0.0, 9)]  # text, height above the cell's centre, font size
                if metric == "success_rate":
                    interval = "[{:.2f}, {:.2f}]".format(*success_interval(cells[i * shape[1] + j]))
                    lines = [(lines[0][0], 0.14, 9), (interval, -0.18, 7)]
                for text, lift, size in lines:
                    axis.text(
                        j,
                        i + lift,
                        text,
                        ha="center",
                        va="center",
                        color="white" if image.norm(value) < 0.5 else "black",
                        fontsize=size,
                    )
            axis.set(
                xticks=range(len(config.scales)),
                xticklabels=[f"{s:g}" for s in config.scales],
                yticks=range(len(config.batches)),
                yticklabels=config.batches,
            )
            axis.set(
                xlabel="guidance scale s",
                ylabel="batch size B",
                title=f"{robot}: {'success rate [95 % CI]' if metric == 'success_rate' else 'mean timesteps'}",
            )
            figure.colorbar(image, ax=axis)
    figure.suptitle(f"Fig. 1: obstacle-free, w/ ID ({config.label(config.sweep_episodes)})")
    return figures.save(figure, path)


def figure_2_requests(config: ReproduceConfig, robot: str) -> list[Request]:
    return [
        Request(robot, scenario, method=method, episodes=config.episodes)
        for method in FIGURE_2_METHODS
        for scenario in FIGURE_2_SCENARIOS
    ]


def figure_2(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Bars of collisions and success, Diffuser vs projection, static and dynamic; the success
    rates with their 95 % Wilson intervals as error bars, as the tables give them."""
    pyplot = figures.pyplot()
    scenarios = FIGURE_2_SCENARIOS
    figure, axes = pyplot.subplots(len(config.robots), 2, figsize=(10, 3.5 * len(config.robots)), squeeze=False)
    for row, robot in zip(axes, config.robots):
        requests = figure_2_requests(config, robot)
        results = {(r.method, r.scenario): cell for r, cell in zip(requests, reproduction.cells(requests))}
        for axis, metric, label in (
            (row[0], "collisions", f"collisions in {config.episodes} episodes"),
            (row[1], "success_rate", "success rate [95 % CI]"),
        ):
            for offset, method in zip((-0.2, 0.2), FIGURE_2_METHODS):
                cells = [results[(method, s)] for s in scenarios]
                heights = np.array([cell[metric] for cell in cells])
                errors = None
                if metric == "success_rate":
                    low, high = np.array([success_interval(cell) for cell in cells]).T
                    errors = [heights - low, high - heights]
                bars = axis.bar(
                    np.arange(len(scenarios)) + offset,
                    heights,
                    width=0.4,
                    yerr=errors,
                    capsize=4,
                    label="Diffuser" if method == "diffuser" else "projection (ours)",
                )
                axis.bar_label(bars, fmt="%.2f" if metric == "success_rate" else "%d")
            axis.set(xticks=range(len(scenarios)), xticklabels=scenarios, ylabel=label, title=robot)
            axis.margins(y=0.15)
            axis.legend(loc="lower right" if metric == "success_rate" else "upper left")
    figure.suptitle(f"Fig. 2: Diffuser vs projection, w/ ID ({config.label(config.episodes)})")
    return figures.save(figure, path)


def robustness_figure(reproduction: Reproduction, config: ReproduceConfig, path: Path) -> Path:
    """Success of every robustness method under every condition, one heat map per robot: where a
    method's row fades, it degrades; each square says its success rate and collisions."""
    pyplot = figures.pyplot()
    methods, conditions = config.methods_of_robustness, ("nominal", *config.perturbations)
    requests = robustness_requests(config)
    results = iter(reproduction.cells(requests))
    figure, axes = pyplot.subplots(
        len(config.robots),
        1,
        figsize=(max(9, 1.1 * len(conditions) + 2), (0.45 * len(methods) + 1.5) * len(config.robots)),
    )
    for axis, robot in zip(np.atleast_1d(axes), config.robots):
        cells = [[next(results) for _ in conditions] for _ in methods]  # robustness_requests' order
        success = np.array([[cell["success_rate"] for cell in row] for row in cells])
        axis.imshow(success, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")  # red 0 to green 1
        for (i, j), rate in np.ndenumerate(success):
            axis.text(j, i, f"{rate:.2f}\n({cells[i][j]['collisions']})", ha="center", va="center", fontsize=8)
        axis.set(xticks=range(len(conditions)), yticks=range(len(methods)), yticklabels=methods, title=robot)
        axis.set_xticklabels(conditions, rotation=30, ha="right")
    episodes = config.robustness_episodes or config.episodes
    figure.suptitle(
        f"Robustness to model mismatch, dynamic scenario: success (collisions), {config.label(episodes)}", fontsize=10
    )
    return figures.save(figure, path)
