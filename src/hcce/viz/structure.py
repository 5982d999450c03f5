"""A champion's structure, agent by agent (the paper's Fig. 1; docs/model.md §3.1, §3.3, §3.4).

:func:`agent_structure` decodes one agent's genome and the genomes of the links onto it with
:func:`hcce.neural.params.decode_network` (the decoding every evaluation uses): its six synapse
sets (radius, rule, learning rate, gain, initial weight, synapse count), its neuron parameters,
and each link's axon terminals on its plane with their active flags. :func:`structure_figure`
draws it: the unit square with the E grid (triangles) and the I grid (squares), each link's
terminals (filled: active, on the plane; hollow: inactive, off it), and one circle per synapse
set of radius ``r_s`` around the target neuron nearest the centre. matplotlib is imported lazily.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hcce.neural.genome import SET_NAMES, SYNAPSE_SETS, decode_link
from hcce.neural.geometry import grid_positions
from hcce.neural.params import decode_network
from hcce.neural.rules import RULE_NAMES
from hcce.neural.spec import NetworkSpec

# link colours: none red or black (those mark the I and E neurons)
LINK_COLOURS = ("#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")


@dataclass(frozen=True)
class SynapseSet:
    name: str  # "A->E", ...
    radius: float
    rule: int
    rule_name: str
    eta: float
    gain: float
    w0: float
    synapses: int


@dataclass(frozen=True)
class LinkTerminals:
    name: str
    source: str
    terminals: np.ndarray  # [n_source, 2] on the target plane
    active: np.ndarray  # [n_source] bool

    @property
    def n_active(self) -> int:
        return int(self.active.sum())


@dataclass(frozen=True)
class AgentStructure:
    name: str
    e_grid: tuple[int, int]
    i_grid: tuple[int, int]
    sets: tuple[SynapseSet, ...]
    neurons: dict[str, dict[str, float]]  # "E"/"I" -> alpha, beta, theta
    links: tuple[LinkTerminals, ...]


def network_structure(
    spec: NetworkSpec, genomes: Mapping[str, np.ndarray]
) -> dict[str, AgentStructure]:
    """Every agent of one assembly (one genome per agent and link), decoded."""
    batch = {name: np.asarray(g, np.float64).reshape(1, -1) for name, g in genomes.items()}
    decoded = decode_network(spec, batch)
    out = {}
    for agent in spec.agents:
        d = decoded[agent.name]
        g = d.genes
        sets = tuple(
            SynapseSet(
                name=SET_NAMES[s],
                radius=float(g.radius[0, s]),
                rule=int(g.rule[0, s]),
                rule_name=RULE_NAMES[int(g.rule[0, s])],
                eta=float(g.eta[0, s]),
                gain=float(g.gain[0, s]),
                w0=float(g.w0[0, s]),
                synapses=int(d.masks[s][0].sum()),
            )
            for s in range(len(SYNAPSE_SETS))
        )
        neurons = {
            pop: {
                "alpha": float(g.alpha[0, p]),
                "beta": float(g.beta[0, p]),
                "theta": float(g.theta[0, p]),
            }
            for p, pop in enumerate(("E", "I"))
        }
        links = []
        for link in spec.links_onto(agent.name):
            n = spec.source_size(link.source)
            t, a = decode_link(batch[link.name][0], n, spec.config, name=link.name)
            links.append(LinkTerminals(link.name, link.source, t, a))
        out[agent.name] = AgentStructure(
            agent.name, agent.e_grid, agent.i_grid, sets, neurons, tuple(links)
        )
    return out


def _centre_neuron(grid: tuple[int, int]) -> np.ndarray:
    pos = grid_positions(grid)
    return pos[np.argmin(np.sum((pos - 0.5) ** 2, axis=1))]


def structure_figure(agent: AgentStructure, ax: Any = None) -> Any:
    """Draw one agent's plane (the paper's Fig. 1); returns the ``Figure``.

    Artists carry ids for checks: ``ax.collections`` with gid ``"active:LINK"`` /
    ``"inactive:LINK"`` (terminals), ``"E"`` / ``"I"`` (neurons); circles ``"radius:SET"``.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    if ax is None:
        fig = Figure(figsize=(7.4, 4.2))
        ax = fig.add_axes((0.06, 0.1, 0.5, 0.8))
    else:
        fig = ax.figure
    ax.add_patch(Rectangle((0, 0), 1, 1, facecolor="#f3f1ea", edgecolor="#555", lw=1, zorder=0))
    e, i = grid_positions(agent.e_grid), grid_positions(agent.i_grid)
    ax.scatter(*e.T, marker="^", s=46, color="#222", zorder=3, gid="E", label="E neuron")
    ax.scatter(*i.T, marker="s", s=40, color="#c0392b", zorder=3, gid="I", label="I neuron")
    for index, link in enumerate(agent.links):
        colour = LINK_COLOURS[index % len(LINK_COLOURS)]
        on, off = link.terminals[link.active], link.terminals[~link.active]
        ax.scatter(*on.reshape(-1, 2).T, marker="o", s=22, color=colour, zorder=4,
                   gid=f"active:{link.name}",
                   label=f"{link.name}: {link.n_active}/{len(link.active)} active")  # fmt: skip
        ax.scatter(*off.reshape(-1, 2).T, marker="o", s=22, facecolors="none",
                   edgecolors=colour, alpha=0.6, zorder=4, gid=f"inactive:{link.name}")  # fmt: skip
    centres = {"E": _centre_neuron(agent.e_grid), "I": _centre_neuron(agent.i_grid)}
    styles = {"A": "-", "E": "--", "I": ":"}
    for (src, tgt), st in zip(SYNAPSE_SETS, agent.sets, strict=True):
        if st.radius <= 0:
            continue
        ax.add_patch(
            Circle(
                tuple(centres[tgt]),
                st.radius,
                fill=False,
                ls=styles[src],
                lw=1.1,
                color="#222" if tgt == "E" else "#c0392b",
                gid=f"radius:{st.name}",
                label=f"{st.name} r={st.radius:.2f} {st.rule_name}, "
                f"η={st.eta:.2g}, g={st.gain:.2f}",
            )
        )
    ax.set_xlim(-0.27, 1.27)
    ax.set_ylim(-0.27, 1.27)
    ax.set_aspect("equal")
    ax.set_xticks([0, 0.5, 1])
    ax.set_yticks([0, 0.5, 1])
    (ec, er), (ic, ir) = agent.e_grid, agent.i_grid
    ax.set_title(f"{agent.name}: E {ec}×{er}, I {ic}×{ir}", fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles, labels, fontsize=6.5, loc="center left", bbox_to_anchor=(1.03, 0.5),
              frameon=False)  # fmt: skip
    return fig
