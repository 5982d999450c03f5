"""Activation patterns of a replayed champion as heat maps on the agent's E grid (docs/model.md §5,
the states of eq. (4)–(6)).

:func:`state_patterns` averages an agent's excitatory activations from a replay trace over the
steps of two states, exactly as the measures choose them (``docs/measures.md``):

* ``"wm"`` (E_wm, PFC): the pair's cue side, delay and response steps;
* ``"choice"`` (E_c, PM): the pair's choice, response steps (pairs without a choice left out);
* ``"reward"`` (E_r, VTA): the arm where the reward came, reward steps.

An agent no measure reads is shown by cue side over delay and response steps (``"wm"``).
:func:`heatmap_figure` draws the patterns on the grid: neuron ``row * columns + column`` sits
at cell centre ``((column + 0.5) / columns, (row + 0.5) / rows)`` (:mod:`hcce.neural.geometry`),
drawn with ``origin="lower"`` so the picture is the plane as :mod:`.structure` draws it.
matplotlib is imported lazily.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from hcce.world.protocol import DELAY, LEFT, NO_CHOICE, RESPONSE, REWARD, RIGHT

KINDS = {
    "wm": "cue side, delay + response steps",
    "choice": "choice, response steps",
    "reward": "rewarded arm, reward steps",
}
SIDES = ((LEFT, "left"), (RIGHT, "right"))


def to_grid(values: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Per-neuron values ``[columns * rows]`` as an image ``[rows, columns]`` (row 0 = y low)."""
    cols, rows = grid
    values = np.asarray(values, np.float64).reshape(-1)
    if values.size != cols * rows:
        raise ValueError(f"{values.size} values do not fill a {cols}x{rows} grid")
    return values.reshape(rows, cols)


def state_patterns(
    trace: Mapping[str, np.ndarray],
    pairs: Mapping[str, np.ndarray],
    agent: str,
    kind: str = "wm",
) -> dict[str, tuple[np.ndarray | None, int]]:
    """``{"left": (mean activation [N] or None, steps), "right": ...}`` over all lifetimes.

    ``trace``: a replay trace (``[steps, K, ...]`` fields and ``act/AGENT``); ``pairs``: the
    replay's per-pair outcome (``pair_choice [K, 2T]`` for ``kind="choice"``).
    """
    if kind not in KINDS:
        raise ValueError(f"unknown state kind {kind!r}; choose one of {sorted(KINDS)}")
    key = f"act/{agent}"
    if key not in trace:
        raise ValueError(f"the replay trace has no activations of {agent!r}")
    act = np.asarray(trace[key], np.float64)  # [steps, K, N]
    phase = np.asarray(trace["phase"])
    pair = np.asarray(trace["pair"])
    if kind == "choice":
        n_pairs = np.asarray(pairs["pair_choice"]).shape[1]
    else:
        n_pairs = int(pair.max()) + 1 if pair.size else 0
    live = pair < n_pairs  # steps past the lifetime count for nothing
    if kind == "wm":
        steps = (phase == DELAY) | (phase == RESPONSE)
        state = np.asarray(trace["cue_side"])
    elif kind == "choice":
        steps = phase == RESPONSE
        chosen = np.asarray(pairs["pair_choice"])  # [K, 2T]
        k = np.broadcast_to(np.arange(pair.shape[1]), pair.shape)
        state = chosen[k, np.clip(pair, 0, n_pairs - 1)]
        steps = steps & (state != NO_CHOICE)
    else:
        steps = phase == REWARD
        state = np.asarray(trace["choice"])
    out = {}
    for side, label in SIDES:
        sel = steps & live & (state == side)
        n = int(sel.sum())
        out[label] = (act[sel].mean(axis=0) if n else None, n)
    return out


def heatmap_figure(
    patterns: Mapping[str, tuple[np.ndarray | None, int] | np.ndarray | None],
    grid: tuple[int, int],
    title: str = "",
    vmax: float | None = None,
) -> Any:
    """One heat map per state (and their difference), on the agent's E grid; a ``Figure``.

    ``patterns``: ``{label: values [N]}`` or ``{label: (values or None, steps)}`` as
    :func:`state_patterns` returns. A state that never occurred is drawn as an empty panel
    saying so. Colours share one scale, ``[0, vmax]`` (default: the largest value).
    """
    from matplotlib.figure import Figure

    items = []
    for label, value in patterns.items():
        values, steps = value if isinstance(value, tuple) else (value, None)
        items.append((label, None if values is None else to_grid(values, grid), steps))
    present = [img for _, img, _ in items if img is not None]
    top = vmax if vmax is not None else max([float(img.max()) for img in present] + [1e-9])
    both = len(present) == 2 and len(items) == 2
    n = len(items) + (1 if both else 0)
    fig = Figure(figsize=(2.6 * n + 0.6, 3.1))
    axes = fig.subplots(1, n, squeeze=False)[0]
    fig.subplots_adjust(top=0.78, bottom=0.05)  # room for the title above the panel titles
    image = None
    for ax, (label, img, steps) in zip(axes, items, strict=False):
        ax.set_xticks([])
        ax.set_yticks([])
        caption = label if steps is None else f"{label} ({steps} steps)"
        ax.set_title(caption, fontsize=9)
        if img is None:
            ax.text(0.5, 0.5, "state never\noccurred", ha="center", va="center", fontsize=9)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            continue
        image = ax.imshow(
            img, origin="lower", extent=(0, 1, 0, 1), vmin=0.0, vmax=top, cmap="viridis"
        )
    if image is not None:
        fig.colorbar(image, ax=list(axes[: len(items)]), shrink=0.8, label="mean activation")
    if both:
        ax = axes[-1]
        diff = items[1][1] - items[0][1]
        lim = max(float(np.abs(diff).max()), 1e-9)
        shown = ax.imshow(
            diff, origin="lower", extent=(0, 1, 0, 1), vmin=-lim, vmax=lim, cmap="RdBu_r"
        )
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{items[1][0]} − {items[0][0]}", fontsize=9)
        fig.colorbar(shown, ax=ax, shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=10, y=0.97)
    return fig
