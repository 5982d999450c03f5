"""The species hierarchy, validated and compiled to index arrays (docs/model.md §6).

Species are held in **preorder from the top CG** (a CG before its members, members in their
declared order); every per-species array of the engine uses that order. The structure is a
tree: one top CG, every other species a member of exactly one CG.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import FitnessExpressionError, HierarchyError
from .expr import Expression, FitnessFn, compile_expression
from .keys import COVERAGE_BASE
from .spec import SpeciesSpec

# One task's program: (task name, compiled expression).
TaskProgram = tuple[tuple[str, Expression], ...]


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """The compiled hierarchy. Index ``i`` everywhere means ``specs[i]`` (preorder)."""

    specs: tuple[SpeciesSpec, ...]
    index: Mapping[str, int]
    parent: np.ndarray  # [S] parent CG index, -1 for the top
    parent_col: np.ndarray  # [S] this species' gene column in its parent's genome
    members: tuple[tuple[int, ...], ...]  # member indices of each CG (() for PS)
    in_subtree: np.ndarray  # [S, S] bool: in_subtree[r, s] <=> s is r or below r
    sizes: np.ndarray  # [S] population sizes
    ps: np.ndarray  # indices of the PS species, in preorder
    evolving: np.ndarray  # [S] bool
    stream_ids: np.ndarray  # [S] uint32: crc32 of the name, the species' RNG branch
    fitness: tuple[TaskProgram, ...]  # per species: eq. (2)-(1) expressions per task
    secondary: tuple[tuple[TaskProgram, ...], ...]  # per species: lexicographic components

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def top(self) -> int:
        return 0

    def is_ps(self, i: int) -> bool:
        return self.specs[i].kind == "ps"

    def subtree(self, r: int) -> np.ndarray:
        return np.flatnonzero(self.in_subtree[r])


def _structure(specs: Sequence[SpeciesSpec]) -> tuple[str, dict[str, str]]:
    """Check names and member references; return the top CG and each species' parent."""
    by_name: dict[str, SpeciesSpec] = {}
    for s in specs:
        if not isinstance(s, SpeciesSpec):
            raise HierarchyError(f"hierarchy entries must be SpeciesSpec, got {type(s).__name__}")
        if s.name in by_name:
            raise HierarchyError(f"species {s.name!r} is declared twice")
        by_name[s.name] = s
    if not by_name:
        raise HierarchyError("the hierarchy declares no species")
    parent: dict[str, str] = {}
    for s in specs:
        for m in s.members:
            if m not in by_name:
                raise HierarchyError(f"CG {s.name!r} lists unknown member species {m!r}")
            if m == s.name:
                raise HierarchyError(f"cycle in the hierarchy: {s.name} -> {s.name}")
            if m in parent:
                raise HierarchyError(
                    f"species {m!r} is a member of two CGs: {parent[m]!r} and {s.name!r}"
                )
            parent[m] = s.name
    for start in by_name:  # one parent each, so a path that revisits a species is a cycle
        path, node = [start], start
        while node in parent:
            node = parent[node]
            if node in path:
                cycle = [*path[path.index(node) :], node]
                raise HierarchyError(f"cycle in the hierarchy: {' -> '.join(reversed(cycle))}")
            path.append(node)
    roots = [s.name for s in specs if s.name not in parent]
    for r in roots:
        if by_name[r].kind == "ps":
            raise HierarchyError(f"PS species {r!r} is not a member of any CG")
    if len(roots) > 1:
        raise HierarchyError(f"two top CGs: {roots[0]!r} and {roots[1]!r} (exactly one allowed)")
    return roots[0], parent


def _program(
    table: Mapping[str, str],
    species: str,
    functions: Mapping[str, FitnessFn] | None,
    measures: Mapping[str, Sequence[str]] | None,
) -> TaskProgram:
    out = []
    for task, text in table.items():
        known = None
        if measures is not None:
            if task not in measures:
                raise FitnessExpressionError(
                    f"species {species!r}: fitness names unknown task {task!r}"
                )
            known = frozenset(measures[task])
        try:
            out.append((task, compile_expression(text, functions, known)))
        except FitnessExpressionError as err:
            raise FitnessExpressionError(f"species {species!r}, task {task!r}: {err}") from None
    return tuple(out)


def _secondary(
    table: Mapping[str, str | Sequence[str]],
    species: str,
    functions: Mapping[str, FitnessFn] | None,
    measures: Mapping[str, Sequence[str]] | None,
) -> tuple[TaskProgram, ...]:
    lists = {t: (v,) if isinstance(v, str) else tuple(v) for t, v in table.items()}
    lengths = {len(v) for v in lists.values()}
    if len(lengths) != 1 or 0 in lengths:
        raise FitnessExpressionError(
            f"species {species!r}: secondary must list the same number (>= 1) of expressions "
            "for every task"
        )
    n = lengths.pop()
    return tuple(
        _program({t: v[j] for t, v in lists.items()}, species, functions, measures)
        for j in range(n)
    )


def build_hierarchy(
    specs: Sequence[SpeciesSpec],
    functions: Mapping[str, FitnessFn] | None = None,
    measures: Mapping[str, Sequence[str]] | None = None,
) -> Hierarchy:
    """Validate ``specs`` and compile them (see :class:`Hierarchy`)."""
    top, parent_of = _structure(specs)
    by_name = {s.name: s for s in specs}
    order: list[str] = []
    stack = [top]
    while stack:  # preorder: a CG, then its members in declared order
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(by_name[name].members))
    index = {n: i for i, n in enumerate(order)}
    ordered = tuple(by_name[n] for n in order)
    S = len(order)
    parent = np.array([index[parent_of[n]] if n in parent_of else -1 for n in order])
    parent_col = np.array(
        [by_name[parent_of[n]].members.index(n) if n in parent_of else -1 for n in order]
    )
    in_subtree = np.eye(S, dtype=bool)
    for i in range(S - 1, -1, -1):  # children come after parents in preorder
        if parent[i] >= 0:
            in_subtree[parent[i]] |= in_subtree[i]
    stream_ids = np.array([zlib.crc32(n.encode()) for n in order], dtype=np.uint32)
    if len(set(stream_ids.tolist())) != S or COVERAGE_BASE in stream_ids:
        raise HierarchyError("two species names share an RNG stream id (crc32); rename one")

    fitness: list[TaskProgram] = []
    secondary: list[tuple[TaskProgram, ...]] = []
    for i, s in enumerate(ordered):  # inherit from the nearest CG above that declares them
        if s.fitness is not None:
            fitness.append(_program(s.fitness, s.name, functions, measures))
        elif parent[i] < 0:
            raise FitnessExpressionError(f"top CG {s.name!r} declares no fitness expression")
        else:
            fitness.append(fitness[parent[i]])
        if s.secondary is not None:
            secondary.append(_secondary(s.secondary, s.name, functions, measures))
        else:
            secondary.append(secondary[parent[i]] if parent[i] >= 0 else ())

    return Hierarchy(
        specs=ordered,
        index=index,
        parent=parent,
        parent_col=parent_col,
        members=tuple(tuple(index[m] for m in s.members) for s in ordered),
        in_subtree=in_subtree,
        sizes=np.array([s.size for s in ordered], dtype=np.int64),
        ps=np.array([i for i, s in enumerate(ordered) if s.kind == "ps"], dtype=np.int64),
        evolving=np.array([s.evolving for s in ordered]),
        stream_ids=stream_ids,
        fitness=tuple(fitness),
        secondary=tuple(secondary),
    )
