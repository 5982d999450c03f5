"""The species hierarchy drawn as a tree (the paper's Fig. 4; docs/model.md §6).

Leaves (PS species) sit left to right in declaration order, each CG centred over its members;
a node's colour says where it came from (frozen blue, seeded green, new grey) and its label
gives name and size. Input: the :class:`hcce.experiments.summary.Node` tree. matplotlib is
imported lazily.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

COLOURS = {"frozen": "#2c6fb5", "seeded": "#3a9a4a", "new": "#888888"}


def origin_class(origin: str) -> str:
    """``"frozen"``, ``"seeded"`` or ``"new"`` of a :class:`Node`'s origin label."""
    if origin.startswith("frozen"):
        return "frozen"
    return "seeded" if origin.startswith("seed") else "new"


def layout(root: Any) -> dict[str, tuple[float, int]]:
    """``{name: (x, depth)}``: leaves at 0, 1, 2, ... in order, parents over their members."""
    out: dict[str, tuple[float, int]] = {}
    leaves = 0

    def place(node: Any, depth: int) -> float:
        nonlocal leaves
        if not node.children:
            x = float(leaves)
            leaves += 1
        else:
            xs = [place(c, depth + 1) for c in node.children]
            x = (min(xs) + max(xs)) / 2
        out[node.name] = (x, depth)
        return x

    place(root, 0)
    return out


def species_tree_figure(root: Any, used: Mapping[str, int] | None = None) -> Any:
    """The tree as a ``Figure``; ``used``: distinct IDs of each species its parent uses (drawn
    on the edge). Node boxes carry gid ``"species:NAME"``."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    pos = layout(root)
    width = max(x for x, _ in pos.values()) + 1
    depth = max(d for _, d in pos.values()) + 1
    fig = Figure(figsize=(max(4.0, 0.62 * width + 0.6), 1.0 * depth + 0.9))
    ax = fig.add_axes((0.01, 0.12, 0.98, 0.86))
    used = used or {}

    def draw(node: Any) -> None:
        x, d = pos[node.name]
        for child in node.children:
            cx, cd = pos[child.name]
            ax.plot([x, cx], [-d, -cd], color="#999", lw=0.8, zorder=1)
            if child.name in used:
                ax.text((x + cx) / 2, -(d + cd) / 2, str(used[child.name]), fontsize=7.5,
                        color="#555", ha="center", va="center", zorder=3,
                        bbox={"fc": "white", "ec": "none", "pad": 0.5})  # fmt: skip
            draw(child)
        leaf = not node.children
        ax.text(x, -d, f"{node.name}\n{node.size}", ha="center", va="center",
                fontsize=8 if leaf else 9, color="white", zorder=4,
                rotation=90 if leaf and len(node.name) > 6 else 0, gid=f"species:{node.name}",
                bbox={"boxstyle": "round,pad=0.3", "fc": COLOURS[origin_class(node.origin)],
                      "ec": "none"})  # fmt: skip

    draw(root)
    ax.set_xlim(-0.7, width - 0.3)
    ax.set_ylim(-(depth - 1) - 0.75, 0.3)
    ax.axis("off")
    handles = [Patch(color=c, label=k) for k, c in COLOURS.items()]
    fig.legend(handles=handles, loc="lower left", ncol=3, fontsize=8, frameon=False,
               title="origin; numbers on edges: distinct IDs used by the parent",
               title_fontsize=8)  # fmt: skip
    return fig
