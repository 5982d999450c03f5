"""An experiment's species hierarchy for the coevo engine, with frozen and seeded species
resolved from earlier runs (docs/model.md §6–§7).

A CG frozen or seeded from a run takes its whole subtree along: ``frozen = "one"`` makes the
CG and everything under it populations of one holding that run's champion (never varied);
``seed = { run = ... }`` starts the CG and its subtree from that run's final populations,
then they evolve. A species may override what it inherits by declaring its own source.
Secondary scores ``"auto"`` follow docs/model.md §5: the fitness expression with every measure
floored at 1e-3, then progress, then lean.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hcce.coevo import EngineConfig, SpeciesSpec
from hcce.coevo.expr import FUNCTIONS
from hcce.experiments.spec import Experiment, ExperimentError, SpeciesDecl

FLOOR = 1e-3
CALLS = frozenset(FUNCTIONS)  # the fitness language's functions: never floored as measures


@dataclass(frozen=True)
class Source:
    """What a redesign takes from an earlier run."""

    name: str
    populations: Mapping[str, np.ndarray]  # final populations by species name
    fitness: Mapping[str, np.ndarray]
    members: Mapping[str, tuple[str, ...]]  # CG members as that run declared them
    champion: Mapping[str, np.ndarray] | None  # champion genomes (CG: ID genes)


def floored(expression: str) -> str:
    """``E_tr * sqrt(E_wm)`` -> ``max(E_tr, 0.001) * sqrt(max(E_wm, 0.001))``."""

    class Floor(ast.NodeTransformer):
        def visit_Call(self, node: ast.Call) -> ast.AST:
            node.args = [self.visit(a) for a in node.args]
            return node

        def visit_Name(self, node: ast.Name) -> ast.AST:
            if node.id in CALLS:
                return node
            return ast.Call(ast.Name("max", ast.Load()), [node, ast.Constant(FLOOR)], [])

    tree = ast.parse(expression, mode="eval")
    return ast.unparse(ast.fix_missing_locations(Floor().visit(tree)))


def secondary_for(decl: SpeciesDecl) -> dict | None:
    if decl.secondary != "auto":
        return decl.secondary
    if not decl.fitness:
        return None
    out = {}
    for task, expr in decl.fitness.items():
        try:
            out[task] = [floored(expr), "progress", "lean"]
        except SyntaxError as exc:
            raise ExperimentError(
                f"species {decl.name!r}, task {task!r}: fitness expression {expr!r} does not "
                f"parse ({exc.msg})"
            ) from None
    return out


def subtree(decls: Mapping[str, SpeciesDecl], name: str) -> list[str]:
    out = [name]
    for member in decls[name].members:
        out += subtree(decls, member)
    return out


def inherited_sources(decls: Mapping[str, SpeciesDecl]) -> dict[str, tuple[str, str | None, str]]:
    """species -> (how: "frozen" | "seed", frozen kind, run) from itself or its nearest CG."""
    out: dict[str, tuple[str, str | None, str]] = {}
    # Walk from the roots down so an inner declaration overrides an outer one.
    parents = {m: d.name for d in decls.values() for m in d.members}
    order = sorted(decls, key=lambda n: _depth(parents, n))
    for name in order:
        d = decls[name]
        if d.frozen is not None:
            source = ("frozen", d.frozen, d.from_run)
        elif d.seed_run is not None:
            source = ("seed", None, d.seed_run)
        else:
            continue
        for below in subtree(decls, name):
            if below == name or (decls[below].frozen is None and decls[below].seed_run is None):
                out[below] = source  # type: ignore[assignment]
    return out


def _depth(parents: Mapping[str, str], name: str) -> int:
    depth = 0
    while name in parents:
        name, depth = parents[name], depth + 1
    return depth


def source_rows(n_source: int, size: int, fitness: np.ndarray | None) -> np.ndarray:
    """Which source rows fill a seeded population of ``size``: the best ``size`` by fitness
    (in their old order) when the source is larger, else all of them cycled, so old row i
    stays at new row i."""
    if n_source >= size:
        order = np.argsort(-fitness, kind="stable") if fitness is not None else np.arange(size)
        return np.sort(order[:size])
    return np.arange(size) % n_source


def remap_ids(genes: np.ndarray, rows: np.ndarray, n_source: int, rng) -> np.ndarray:
    """CG genes into a member whose population was re-drawn by ``rows``: an old ID goes to
    the new row that holds that individual, or to a random row if it was dropped."""
    new_of_old = np.full(n_source, -1)
    for new, old in enumerate(rows):
        if new_of_old[old] < 0:
            new_of_old[old] = new
    mapped = new_of_old[np.clip(genes, 0, n_source - 1)]
    lost = mapped < 0
    mapped[lost] = rng.integers(0, len(rows), int(lost.sum()))
    return mapped


def _source(sources: Mapping[str, Source], run: str, species: str) -> Source:
    if run not in sources:
        raise ExperimentError(f"species {species!r} comes from run {run!r}, which was not given")
    return sources[run]


def build_species(exp: Experiment, sources: Mapping[str, Source]) -> list[SpeciesSpec]:
    decls = {d.name: d for d in exp.species}
    origin = inherited_sources(decls)
    # Rows each seeded species takes from its source, so CG genes can follow them.
    picked = {}
    for d in exp.species:
        how = origin.get(d.name)
        if how and how[0] == "seed" and d.name in sources.get(how[2], _EMPTY).populations:
            src = sources[how[2]]
            n = np.asarray(src.populations[d.name]).shape[0]
            picked[d.name] = (source_rows(n, d.size, src.fitness.get(d.name)), n)
    specs = []
    for d in exp.species:
        kw: dict = {
            "name": d.name,
            "kind": d.kind,
            "size": d.size,
            "fitness": d.fitness,
            "secondary": secondary_for(d),
            "operators": d.operators,
        }
        if d.kind == "ps":
            kw["genome_length"] = d.genome_length
        else:
            kw["members"] = d.members
        how = origin.get(d.name)
        if how is not None:
            mode, frozen, run = how
            src = _source(sources, run, d.name)
            kw.update(_from_source(d, src, mode, frozen, picked))
        specs.append(SpeciesSpec(**kw))
    return specs


_EMPTY = Source("", {}, {}, {}, None)


def _from_source(
    d: SpeciesDecl, src: Source, mode: str, frozen: str | None, picked: Mapping
) -> dict:
    if d.name not in src.populations:
        if mode == "frozen":
            raise ExperimentError(f"frozen species {d.name!r} is missing from run {src.name!r}")
        return {}  # a new member of a seeded CG: random
    pop = np.asarray(src.populations[d.name])
    cg = d.kind == "cg"
    out: dict = {"seed_members": tuple(src.members[d.name])} if cg else {}
    if mode == "frozen" and frozen == "one":
        if src.champion is None or d.name not in src.champion:
            raise ExperimentError(f"run {src.name!r} has no champion for frozen {d.name!r}")
        genome = np.asarray(src.champion[d.name])[None]
        # Under a frozen CG every member is a population of one: its ID genes become 0.
        seed = np.zeros_like(genome, dtype=np.int64) if cg else genome
        return {**out, "frozen": "one", "size": 1, "seed_population": seed}
    if mode == "frozen":
        return {**out, "frozen": "population", "size": None, "seed_population": pop}
    rows, _ = picked[d.name]
    seed = pop[rows].copy()
    if cg:
        rng = np.random.default_rng(0)  # fixed: the seeded start is part of the experiment
        for j, member in enumerate(src.members[d.name]):
            if member in picked:
                seed[:, j] = remap_ids(seed[:, j], *picked[member], rng)
    return {**out, "seed_population": seed}


def engine_config(
    exp: Experiment, measures: Mapping[str, tuple[str, ...]], chunk_size: int | None = None
) -> EngineConfig:
    """``chunk_size``: the evaluation chunk (default the experiment's; the evaluating
    device's: ``hcce.experiments.evaluator.Evaluator.chunk_size``)."""
    ev = exp.evaluation
    return EngineConfig(
        coverage=ev.coverage,
        chunk_size=chunk_size or ev.chunk_size,
        champion_candidates=ev.champion_candidates,
        champion_lifetimes=ev.champion_lifetimes,
        measures={t: tuple(m) for t, m in measures.items()},
    )
