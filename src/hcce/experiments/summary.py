"""What ``hcce validate`` prints: the species tree with sizes and where each comes from, and
the evaluation budget of one epoch."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from hcce.experiments.build import inherited_sources
from hcce.experiments.spec import Experiment


@dataclass(frozen=True)
class Node:
    name: str
    kind: str
    size: int
    origin: str  # "new" | "seeded from RUN" | "frozen (one|population) from RUN"
    children: tuple[Node, ...]


def species_tree(exp: Experiment, present: Mapping[str, Sequence[str]] | None = None) -> Node:
    """The hierarchy from the top CG down. ``present`` (run -> species names its populations
    hold, as recorded by the runner) tells the new members of a seeded CG from the seeded
    ones; without it, every species under a seeded CG reads as seeded."""
    decls = {d.name: d for d in exp.species}
    origin = inherited_sources(decls)
    members = {m for d in exp.species for m in d.members}
    top = next(d.name for d in exp.species if d.name not in members)

    def node(name: str) -> Node:
        d = decls[name]
        how = origin.get(name)
        if how is None:
            label = "new"
        elif how[0] == "seed" and present is not None and name not in present.get(how[2], ()):
            label = f"new (not in {how[2]})"
        elif how[0] == "seed":
            label = f"seeded from {how[2]}"
        else:
            label = f"frozen ({how[1]}) from {how[2]}"
        size = 1 if how and how[0] == "frozen" and how[1] == "one" else (d.size or 0)
        return Node(name, d.kind, size, label, tuple(node(m) for m in d.members))

    return node(top)


def epoch_budget(exp: Experiment) -> dict[str, int]:
    """Assemblies per epoch: the top CG's individuals, plus at most one coverage evaluation
    per individual of every evolving lower species (coverage ``best``/``random``)."""
    tree = species_tree(exp)
    lower = 0

    def walk(n: Node) -> None:
        nonlocal lower
        for c in n.children:
            if not c.origin.startswith("frozen"):
                lower += c.size
            walk(c)

    walk(tree)
    top = tree.size
    cover = lower if exp.evaluation.coverage != "none" else 0
    lifetimes = len(exp.tasks) * exp.evaluation.lifetimes
    return {
        "top_assemblies": top,
        "max_coverage": cover,
        "max_evaluations": top + cover,
        "lifetimes_per_evaluation": lifetimes,
        "steps_per_lifetime": exp.world.lifetime_steps,
        "max_assembly_steps": (top + cover) * lifetimes * exp.world.lifetime_steps,
    }
