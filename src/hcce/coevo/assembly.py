"""Assemblies of one epoch (docs/model.md §6): resolution, coverage, de-duplication.

An assembly row holds one ID per species (``[S]``, preorder) and a **credited root**: the
species whose subtree the row is a membership for. Every top-CG individual resolves, level by
level, to a row credited at the top (the whole row). Coverage rows are credited only at the
substituted individual's species: the individual and the subtree it resolves to (for a CG
individual, its own lower-level members, resolved from its genes) -- never its cooperators.

Coverage runs top-down (preorder): an evolving species' individuals not credited by any row
so far -- the top rows and the coverage rows of the CGs above it -- each get one row built
from a base assembly with the individual's subtree substituted:

* ``best``: the base is the previous epoch's best assembly (by the top species' fitness),
  taken as IDs: the current individuals in those slots (elites keep their slots, so it is
  mostly the same individuals); in the first epoch one random assembly;
* ``random``: a fresh random assembly per uncovered individual (one ID per species, uniform);
* ``none``: no coverage; an individual no top row uses gets fitness 0.

Identical assemblies -- the same (species, ID) for every PS species -- are evaluated once;
rows keep their own credit, so each membership gets the fitness of its distinct assembly.
Distinct IDs can still carry identical genomes (a clone kept unchanged by variation, a frozen
species' copies): :func:`distinct_genomes` finds assemblies whose every genome is the same,
byte for byte, so that those too are evaluated once. That is exact because an evaluation's
measures depend on its genomes and the epoch's key only, not on IDs or batch positions. An
evaluator may know more sameness (distinct genomes that decode to one network): ``ask``
takes its ``distinct`` too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .hierarchy import Hierarchy
from .keys import COVERAGE_BASE, branch_rng


@dataclass(frozen=True, eq=False)
class Assemblies:
    ids: np.ndarray  # [R, S] int64: the ID of every species in every row
    root: np.ndarray  # [R] int64: credited subtree root (0 = top, the whole row)
    unique: np.ndarray  # [K, P] int64: PS IDs of the distinct assemblies (lexicographic)
    inverse: np.ndarray  # [R] int64: row -> distinct assembly
    n_top: int

    @property
    def n_rows(self) -> int:
        return int(self.ids.shape[0])

    @property
    def n_unique(self) -> int:
        return int(self.unique.shape[0])


def resolve(h: Hierarchy, pops: Sequence[np.ndarray], root: int, ids: np.ndarray) -> np.ndarray:
    """Rows ``[M, S]`` resolving individuals ``ids`` of species ``root`` down to the PS level;
    columns outside ``root``'s subtree are -1."""
    out = np.full((len(ids), len(h.specs)), -1, dtype=np.int64)
    out[:, root] = ids
    for c in h.subtree(root)[1:]:  # preorder: a member's parent column is filled already
        p = h.parent[c]
        out[:, c] = pops[p][out[:, p], h.parent_col[c]]
    return out


def random_rows(h: Hierarchy, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random assemblies: one uniform ID per species."""
    return rng.integers(0, h.sizes[None, :], size=(n, len(h.specs)), dtype=np.int64)


def build(
    h: Hierarchy,
    pops: Sequence[np.ndarray],
    coverage: str,
    best_assembly: np.ndarray | None,
    coverage_words: tuple[int, ...],
) -> Assemblies:
    """All assemblies of an epoch; ``coverage_words`` is the epoch's coverage stream key."""
    top = h.top
    rows = [resolve(h, pops, top, np.arange(h.sizes[top], dtype=np.int64))]
    roots = [np.zeros(h.sizes[top], dtype=np.int64)]
    n_top = int(h.sizes[top])
    if coverage != "none":
        credited = [np.zeros(n, dtype=bool) for n in h.sizes]
        for c in range(len(h.specs)):
            credited[c][rows[0][:, c]] = True
        base = None
        if coverage == "best":
            if best_assembly is None or np.any(best_assembly < 0):
                base = random_rows(h, branch_rng(coverage_words, COVERAGE_BASE), 1)[0]
            else:
                base = np.asarray(best_assembly, dtype=np.int64)
        for s in range(1, len(h.specs)):
            if not h.evolving[s]:
                continue
            missing = np.flatnonzero(~credited[s])
            if missing.size == 0:
                continue
            if coverage == "random":  # drawn for the whole population: independent of usage
                draws = random_rows(h, branch_rng(coverage_words, h.stream_ids[s]), h.sizes[s])
                new = draws[missing]
            else:
                new = np.repeat(base[None, :], missing.size, axis=0)  # type: ignore[index]
            sub = h.subtree(s)
            new[:, sub] = resolve(h, pops, s, missing)[:, sub]
            for c in sub:
                credited[c][new[:, c]] = True
            rows.append(new)
            roots.append(np.full(missing.size, s, dtype=np.int64))
    ids = np.concatenate(rows)
    unique, inverse = np.unique(ids[:, h.ps], axis=0, return_inverse=True)
    return Assemblies(ids, np.concatenate(roots), unique, inverse.reshape(-1), n_top)


def batch(h: Hierarchy, pops: Sequence[np.ndarray], ps_ids: np.ndarray) -> dict[str, np.ndarray]:
    """The evaluator's input: PS species name -> genomes ``[K, d]`` of the given PS IDs."""
    return {h.specs[s].name: pops[s][ps_ids[:, j]] for j, s in enumerate(h.ps.tolist())}


def distinct_rows(contents: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``keep`` (``[U]``: the first row of each distinct content, in row order) and ``expand``
    (``[K]``: each row's index into ``keep``) of ``K`` rows given as bytes."""
    first: dict[bytes, int] = {}  # a content -> its index in keep, numbered as first seen
    expand = np.array([first.setdefault(c, len(first)) for c in contents], np.int64)
    _, keep = np.unique(expand, return_index=True)
    return keep.astype(np.int64), expand


def distinct_genomes(batch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`distinct_rows` of ``batch``'s assemblies by their genomes' bytes, so that
    ``batch[n][keep][expand] == batch[n]``. The first row of each stays in batch order (the
    sorted-ID order that puts related assemblies side by side). Bytes, not values: ``-0.0``
    and ``0.0`` (or two NaNs) count as different, never merged wrongly.
    """
    names = sorted(batch)
    k = len(batch[names[0]])
    raw = np.concatenate(
        [np.ascontiguousarray(batch[n]).reshape(k, -1).view(np.uint8) for n in names], axis=1
    )
    return distinct_rows([row.tobytes() for row in raw])
