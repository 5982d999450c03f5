"""Fitness per species per epoch and the measures of each epoch's best assembly (docs/model.md §6),
read from a run's metrics database (:class:`hcce.store.Metrics`). matplotlib is imported lazily.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hcce.brain.measures import MEASURES

Series = Mapping[str, np.ndarray]  # {"epoch": [...], "best": [...], ...}


def read_fitness(metrics: Any) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """``{species: {task: {"epoch", "best", "mean", "median", ...}}}``; task ``""`` is eq. (1)'s
    product over tasks (what the engine logs)."""
    tasks: dict[str, set[str]] = {}
    for row in metrics.rows("species"):
        tasks.setdefault(row[1], set()).add(row[2])
    return {
        name: {task: metrics.species(name, task) for task in sorted(ts)}
        for name, ts in tasks.items()
    }


def read_measures(metrics: Any) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """``{task: {measure: {"epoch", "value"}}}`` of each epoch's best assembly."""
    names: dict[str, set[str]] = {}
    for _, task, measure, _ in metrics.rows("measures"):
        names.setdefault(task, set()).add(measure)
    return {task: {m: metrics.measure(m, task) for m in sorted(ms)} for task, ms in names.items()}


def _grid(n: int, cols: int) -> tuple[int, int]:
    cols = max(1, min(cols, n))
    return (n + cols - 1) // cols, cols


def fitness_figure(
    stats: Mapping[str, Mapping[str, Series]], order: Sequence[str] | None = None, cols: int = 4
) -> Any:
    """One panel per species: best (solid) and median (dashed) fitness per epoch, one colour
    per task (``""`` = eq. (1)'s product, labelled "all tasks"). Species whose fitness is 0
    at every epoch share one panel that names them, instead of a flat panel each."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    names = [n for n in (order or sorted(stats)) if n in stats]
    if not names:
        raise ValueError("no species statistics to plot")
    flat = [n for n in names if _all_zero(stats[n])]
    if len(flat) > 1:
        names = [n for n in names if n not in flat]
    rows, cols = _grid(len(names) + (len(flat) > 1), cols)
    fig = Figure(figsize=(3.0 * cols, 2.3 * rows + 0.4))
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, name in zip(axes, names, strict=False):
        for index, (task, s) in enumerate(sorted(stats[name].items())):
            colour = f"C{index}"
            label = task or "all tasks"
            marker = "o" if len(s["epoch"]) < 3 else None
            ax.plot(s["epoch"], s["best"], color=colour, marker=marker, ms=3, label=f"{label} best")
            ax.plot(s["epoch"], s["median"], color=colour, ls="--", marker=marker, ms=3,
                    label=f"{label} median")  # fmt: skip
        highest = max([float(np.nanmax(s["best"])) for s in stats[name].values()
                       if np.isfinite(s["best"]).any()] + [1e-3])  # fmt: skip
        ax.set_ylim(-0.03 * highest, 1.08 * highest)  # fitness >= 0; a flat 0 sits at the foot
        ax.set_title(name, fontsize=9)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        ax.set_xlabel("epoch", fontsize=7)
    spare = axes[len(names) :]
    if len(flat) > 1:  # the grid was sized with one panel for them
        ax, spare = spare[0], spare[1:]
        ax.axhline(0, color="grey")
        ax.set_title(f"fitness 0 at every epoch ({len(flat)})", fontsize=9)
        ax.text(0.5, 0.5, "\n".join(_wrap(flat)), transform=ax.transAxes, ha="center",
                va="center", fontsize=7)  # fmt: skip
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in spare:
        ax.set_visible(False)
    if names:
        axes[0].legend(fontsize=6)
    axes[0].set_ylabel("fitness", fontsize=8)
    fig.tight_layout()
    return fig


def _all_zero(per_task: Mapping[str, Series]) -> bool:
    return all(not np.nanmax(np.abs(s["best"]), initial=0.0) for s in per_task.values())


def _wrap(names: Sequence[str], width: int = 34) -> list[str]:
    lines, line = [], ""
    for n in names:
        if line and len(line) + len(n) + 2 > width:
            lines.append(line)
            line = ""
        line = f"{line}, {n}" if line else n
    return [*lines, line] if line else lines


def measures_figure(measures: Mapping[str, Mapping[str, Series]]) -> Any:
    """One panel per task: E_tr, E_wm, E_c, E_r (those logged) of each epoch's best assembly,
    and its progress score (grey, dashed)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    tasks = sorted(measures)
    if not tasks:
        raise ValueError("no measures to plot")
    fig = Figure(figsize=(3.6 * len(tasks) + 0.4, 2.9))
    axes = fig.subplots(1, len(tasks), squeeze=False)[0]
    for ax, task in zip(axes, tasks, strict=True):
        ms = measures[task]
        for index, m in enumerate(MEASURES):
            if m in ms:
                s = ms[m]
                marker = "o" if len(s["epoch"]) < 3 else None
                ax.plot(s["epoch"], s["value"], color=f"C{index}", marker=marker, ms=3, label=m)
        if "progress" in ms:
            s = ms["progress"]
            ax.plot(s["epoch"], s["value"], color="grey", ls="--", label="progress")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"task {task}", fontsize=9)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("epoch", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    fig.tight_layout()
    return fig
