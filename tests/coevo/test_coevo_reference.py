"""Random hierarchies against a plain-Python reference of resolution, coverage and eq. (1)-(2)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hcce import coevo
from hcce.coevo import assembly
from hcce.coevo.fitness import assign


def random_species(rng: np.random.Generator) -> list[coevo.SpeciesSpec]:
    """A random tree: CGs hang below earlier CGs, PS species below any CG; some frozen."""
    n_cg, n_ps = int(rng.integers(1, 4)), int(rng.integers(1, 6))
    members: dict[str, list[str]] = {f"G{i}": [] for i in range(n_cg)}
    for i in range(1, n_cg):
        members[f"G{int(rng.integers(0, i))}"].append(f"G{i}")
    ps_names = [f"P{j}" for j in range(n_ps)]
    for p in ps_names:
        members[f"G{int(rng.integers(0, n_cg))}"].append(p)
    for ms in members.values():  # no empty CG
        if not ms:
            ps_names.append(f"P{len(ps_names)}")
            ms.append(ps_names[-1])
    specs = []
    for g, ms in members.items():
        fitness = {"t1": "m1", "t2": "m2"} if g == "G0" else None
        if g != "G0" and rng.random() < 0.3:
            fitness = {"t1": "m1 * m2 + 0.5"}
        specs.append(coevo.cg(g, int(rng.integers(1, 7)), ms, fitness=fitness))
    for p in ps_names:
        d = int(rng.integers(1, 4))
        if rng.random() < 0.2:
            src = rng.random((3, d))
            specs.append(coevo.ps(p, None, d, frozen="population", seed_population=src))
        else:
            specs.append(coevo.ps(p, int(rng.integers(1, 7)), d))
    return specs


def evaluate(batch: dict, key) -> dict:
    """Deterministic in the genomes: two tasks with different winners."""
    x = sum(np.sum(np.sin(7.0 * (j + 1) * g), axis=1) for j, g in enumerate(batch.values()))
    return {"t1": {"m1": np.cos(x) ** 2, "m2": np.sin(x) ** 2}, "t2": {"m2": np.sin(3 * x) ** 2}}


def reference_resolve(h, pops, s: int, i: int, out: dict) -> None:
    out[s] = i
    for j, m in enumerate(h.members[s]):
        reference_resolve(h, pops, m, int(pops[s][i, j]), out)


@given(seed=st.integers(0, 10**6), coverage=st.sampled_from(["best", "random", "none"]))
def test_against_reference(seed: int, coverage: str) -> None:
    rng = np.random.default_rng(seed)
    engine = coevo.make_engine(random_species(rng), coevo.EngineConfig(coverage=coverage))
    h = engine.hierarchy
    state = coevo.init(engine, seed)
    pops = [np.asarray(state.populations[n]) for n in h.names]
    best = None if rng.random() < 0.5 else np.array([int(rng.integers(0, n)) for n in h.sizes])
    asm = assembly.build(h, pops, coverage, best, (seed, 1))
    S = len(h.names)

    # Resolution: every row's credited subtree is what the genes say, recursively.
    for r in range(asm.n_rows):
        root = int(asm.root[r])
        want: dict[int, int] = {}
        reference_resolve(h, pops, root, int(asm.ids[r, root]), want)
        assert {c: int(asm.ids[r, c]) for c in want} == want
        assert set(want) == set(np.flatnonzero(h.in_subtree[root]).tolist())
        assert all(0 <= asm.ids[r, c] < h.sizes[c] for c in range(S))
    assert asm.root[: asm.n_top].tolist() == [0] * int(h.sizes[0])
    if coverage == "best" and best is not None:
        for r in range(asm.n_top, asm.n_rows):  # outside the subtree: the base's IDs
            outside = ~h.in_subtree[asm.root[r]]
            assert asm.ids[r, outside].tolist() == best[outside].tolist()

    # Coverage: every evolving individual is credited somewhere, once per coverage row at most.
    credit = [set() for _ in range(S)]
    for r in range(asm.n_rows):
        for c in np.flatnonzero(h.in_subtree[asm.root[r]]):
            credit[c].add(int(asm.ids[r, c]))
    for s in range(S):
        if coverage != "none" and h.evolving[s]:
            assert credit[s] == set(range(int(h.sizes[s])))
    substituted = [
        (int(asm.root[r]), int(asm.ids[r, asm.root[r]])) for r in range(asm.n_top, asm.n_rows)
    ]
    assert len(substituted) == len(set(substituted))

    # De-duplication: distinct PS tuples, each row mapped to its own.
    np.testing.assert_array_equal(asm.unique[asm.inverse], asm.ids[:, h.ps])
    assert len({tuple(u) for u in asm.unique}) == asm.n_unique

    # eq. (2) then eq. (1), naively, per individual.
    measures = evaluate(assembly.batch(h, pops, asm.unique), None)
    fitness, _ = assign(h, asm, measures)
    for s in range(S):
        program = h.fitness[s]
        for i in range(int(h.sizes[s])):
            per_task = []
            for task, expr in program:
                values = [
                    expr(measures[task], asm.n_unique)[asm.inverse[r]]
                    for r in range(asm.n_rows)
                    if h.in_subtree[asm.root[r], s] and asm.ids[r, s] == i
                ]
                per_task.append(max(values) if values else None)
            want = 0.0 if None in per_task else float(np.prod(per_task))
            assert np.isclose(fitness[s][i], want, rtol=1e-12, atol=0), (s, i)
