"""The paper's Figs. 5–6 for a replayed champion: one lifetime's robot paths, trial by trial.

Layout (as in the paper): a cue column, then one panel per trial; the top row holds the
pairs whose cue was on the right, the bottom row those with the cue on the left; the
rewarded (correct) arm is shaded and each panel says whether the choice was correct. Below,
the fraction of lifetimes in which each trial was correct. matplotlib is imported lazily.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hcce.viz.maze import plot_paths
from hcce.world.config import WorldConfig
from hcce.world.protocol import BOTH, LEFT, RIGHT


def _bare(ax: Any) -> None:
    """Small panels: no legend, ticks or axis labels (the maze itself is the scale)."""
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("")
    ax.set_ylabel("")


def trial_figure(replay: Any, world: WorldConfig, lifetime: int = 0, title: str = "") -> Any:
    """``replay``: an :class:`hcce.experiments.replay.Replay` with its trace."""
    from matplotlib.figure import Figure

    if replay.trace is None:
        raise ValueError("the figure needs a replay with its per-step trace")
    trials, m = world.trials, world.pair_steps
    pos = np.asarray(replay.trace["pos"])[:, lifetime]  # [steps, 2]
    cue = np.asarray(replay.pairs["pair_cue_side"])[lifetime]
    correct = np.asarray(replay.pairs["pair_correct_side"])[lifetime]
    rewarded = np.asarray(replay.pairs["pair_rewarded"])[lifetime]
    fig = Figure(figsize=(1.9 * (trials + 1), 5.6))
    grid = fig.add_gridspec(3, trials + 1, height_ratios=[1, 1, 0.55])
    for row, side in enumerate((RIGHT, LEFT)):
        ax = fig.add_subplot(grid[row, 0])
        plot_paths(world.maze, [np.zeros((0, 2))], cue_sides=[side], ax=ax)
        _bare(ax)
        ax.set_title(f"cue {'right' if side == RIGHT else 'left'}", fontsize=9)
        for trial in range(trials):
            pair = next(p for p in (2 * trial, 2 * trial + 1) if cue[p] == side)
            ax = fig.add_subplot(grid[row, trial + 1])
            path = pos[pair * m : (pair + 1) * m]
            # Under `any` both arms are rewarded: an empty second path shades the other arm.
            both = correct[pair] == BOTH
            plot_paths(
                world.maze,
                [path, np.zeros((0, 2))] if both else [path],
                cue_sides=[side, None] if both else [side],
                reward_sides=[LEFT, RIGHT] if both else [int(correct[pair])],
                ax=ax,
            )
            _bare(ax)
            ax.set_title(
                f"trial {trial + 1}: {'correct' if rewarded[pair] else 'wrong'}", fontsize=9
            )
    ax = fig.add_subplot(grid[2, :])
    success = np.asarray(replay.trial_correct, float).mean(0)
    ax.bar(np.arange(1, trials + 1), success, color="#4a7ab5")
    ax.set_ylim(0, 1)
    ax.set_xticks(np.arange(1, trials + 1))
    ax.set_xlabel("trial")
    ax.set_ylabel(f"correct ({len(replay.trial_correct)} lifetimes)")
    n = len(replay.trial_correct)
    fig.suptitle(
        title
        or f"{replay.task.upper()} rewards: the paths of lifetime {lifetime + 1} of {n}; "
        f"below, every trial over all {n}",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.legend(handles=_legend_handles(), loc="lower center", ncol=6, fontsize=8, frameon=False)
    return fig


def _legend_handles() -> list:
    """What the panels draw, once for the whole figure."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [
        Line2D([], [], color="C0", lw=1.2, label="robot path"),
        Line2D([], [], marker="o", color="C0", ls="", ms=4, label="start"),
        Line2D([], [], marker="x", color="C0", ls="", ms=6, label="end"),
        Line2D(
            [],
            [],
            marker="*",
            color="gold",
            mec="darkorange",
            ls="",
            ms=10,
            label="cue lamp (on for the first steps)",
        ),
        Patch(facecolor="#9fdf9f", label="rewarded end zone"),
        Line2D([], [], marker="o", color="green", ls="", ms=4, label="reward source (light)"),
    ]
