"""Figure of the T-maze with robot paths, cue side and reward side (the paper's Figs. 5–6).

matplotlib is imported inside the function (docs/model.md §2) and drawn with the Agg canvas through
``matplotlib.figure.Figure`` (no pyplot, no global state), so it works headless.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hcce.world.config import MazeConfig
from hcce.world.maze import build_maze

_SIDE = ("left", "right")


def _side_index(side: int | str | None) -> int | None:
    if side is None:
        return None
    if isinstance(side, str):
        if side.lower() not in _SIDE:
            raise ValueError(f"unknown side {side!r}; use 'left', 'right', 0 or 1")
        return _SIDE.index(side.lower())
    if int(side) not in (0, 1):
        raise ValueError(f"unknown side {side!r}; use 'left', 'right', 0 or 1")
    return int(side)


def plot_paths(
    maze: MazeConfig,
    paths: Sequence[np.ndarray] | np.ndarray,
    cue_sides: Sequence[int | str | None] | None = None,
    reward_sides: Sequence[int | str | None] | None = None,
    ax: Any = None,
    labels: Sequence[str] | None = None,
    title: str | None = None,
) -> Any:
    """Draw the maze and robot paths; return the matplotlib ``Figure``.

    ``paths``: one (N, 2) array of robot centres per path (or one (N, 2) array). For each
    path, ``cue_sides[i]`` marks the lit lamp (a gold star on that stem wall) and
    ``reward_sides[i]`` the rewarded end zone (shaded green); sides are
    0/``"left"`` or 1/``"right"`` (``hcce.world.LEFT``/``RIGHT``) or None. Paths start with a
    circle and end with a cross. With ``ax`` it draws into that Axes.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    if isinstance(paths, np.ndarray) and paths.ndim == 2:
        paths = [paths]
    paths = [np.asarray(p, float).reshape(-1, 2) for p in paths]
    n = len(paths)
    cues = [_side_index(s) for s in ([None] * n if cue_sides is None else cue_sides)]
    rewards = [_side_index(s) for s in ([None] * n if reward_sides is None else reward_sides)]
    if len(cues) != n or len(rewards) != n:
        raise ValueError(f"need one cue side and one reward side per path ({n} paths)")

    geo = build_maze(maze)
    if ax is None:
        fig = Figure(figsize=(4.0, 4.2))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    for side, (x0, y0, x1, y1) in enumerate(geo.end_zones):
        rewarded = side in rewards
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor="#9fdf9f" if rewarded else "#e4e4f0",
                edgecolor="none",
                zorder=0,
                label="rewarded end zone" if rewarded else None,
            )
        )
    for a, b in geo.walls:
        ax.plot([a[0], b[0]], [a[1], b[1]], color="black", lw=2, solid_capstyle="round")
    ax.plot(*geo.reward_sources.T, "o", color="green", ms=4, label="reward source")
    colours = [f"C{i % 10}" for i in range(n)]
    for side in sorted({c for c in cues if c is not None}):
        lamp = geo.lamps[side]
        ax.plot(*lamp, "*", color="gold", mec="darkorange", ms=16, zorder=5, label="cue lamp")
    for i, path in enumerate(paths):
        label = labels[i] if labels is not None else None
        ax.plot(path[:, 0], path[:, 1], color=colours[i], lw=1.2, label=label)
        if len(path):
            ax.plot(*path[0], "o", color=colours[i], ms=4)
            ax.plot(*path[-1], "x", color=colours[i], ms=6)
    ax.set_aspect("equal")
    margin = 0.02
    ax.set_xlim(geo.bounds[0] - margin, geo.bounds[2] + margin)
    ax.set_ylim(geo.bounds[1] - margin, geo.bounds[3] + margin)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    handles, names = ax.get_legend_handles_labels()
    unique = dict(zip(names, handles, strict=True))
    if unique:
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc="lower right")
    return fig
