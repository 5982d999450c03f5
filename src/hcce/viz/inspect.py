"""``hcce inspect``: the decoded champion as Rich tables (docs/model.md §3.3, §3.4, §6).

Per agent the six synapse sets (radius, rule by name, learning rate, gain, initial weight,
synapse count) and the neuron parameters (alpha, beta, theta of E and I); per link the active
terminals; per species its kind, size and where it came from (frozen, seeded, new). The
numbers come from :func:`hcce.viz.structure.network_structure`, the decoding every evaluation
uses. No matplotlib here.
"""

from __future__ import annotations

from typing import Any

from rich import box
from rich.table import Table

from hcce.viz.structure import network_structure

_STYLE = {"title_justify": "left", "box": box.SIMPLE_HEAD}


def _g(value: float) -> str:
    return f"{value:.4g}"


def inspect_tables(champion: Any) -> list[Any]:
    """Rich renderables for a loaded :class:`hcce.experiments.replay.Champion`."""
    from hcce.experiments.summary import species_tree

    exp = champion.experiment
    spec = exp.model
    out: list[Any] = []
    re = champion.record.get("reevaluation") or {}
    score = re.get("score")
    out.append(
        f"[bold]champion[/] {champion.source}\n  experiment {exp.name}, seed "
        f"{champion.record.get('seed')}, commit {champion.record.get('commit')}, "
        f"re-evaluation score {'—' if score is None else _g(float(score))}"
    )
    structures = network_structure(spec, champion.genomes)
    for name, agent in structures.items():
        e, i = agent.e_grid, agent.i_grid
        t = Table(title=f"agent {name} (E {e[0]}x{e[1]}, I {i[0]}x{i[1]})", **_STYLE)
        for col in ("set", "radius", "rule", "eta", "gain", "w0", "synapses"):
            t.add_column(col)
        for s in agent.sets:
            t.add_row(s.name, _g(s.radius), f"{s.rule} {s.rule_name}", _g(s.eta), _g(s.gain),
                      _g(s.w0), str(s.synapses))  # fmt: skip
        out.append(t)
        n = Table(title=f"agent {name}: neurons", **_STYLE)
        for col in ("population", "alpha", "beta", "theta"):
            n.add_column(col)
        for pop, v in agent.neurons.items():
            n.add_row(pop, _g(v["alpha"]), _g(v["beta"]), _g(v["theta"]))
        out.append(n)
    links = Table(title="links: axon terminals on the target plane", **_STYLE)
    for col in ("link", "source", "target", "active terminals"):
        links.add_column(col)
    for link in spec.links:
        lt = next(x for x in structures[link.target].links if x.name == link.name)
        links.add_row(link.name, link.source, link.target, f"{lt.n_active} of {len(lt.active)}")
    out.append(links)
    species = Table(title="species", **_STYLE)
    for col in ("species", "kind", "size", "origin", "ID"):
        species.add_column(col)
    ids = champion.record.get("ids") or {}

    def walk(node: Any, depth: int) -> None:
        kind = "CG" if node.kind == "cg" else "PS"
        species.add_row("  " * depth + node.name, kind, str(node.size), node.origin,
                        str(ids.get(node.name, "—")))  # fmt: skip
        for child in node.children:
            walk(child, depth + 1)

    walk(species_tree(exp, (champion.record.get("meta") or {}).get("source_species")), 0)
    out.append(species)
    return out
