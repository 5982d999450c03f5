"""The evolutionary step: elitism, preserved IDs, no dangling gene, frozen species untouched."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hcce import coevo
from hcce.coevo.fitness import ranking
from hcce.coevo.operators import n_elite, step
from hcce.coevo.toys import separable_evaluator, separable_targets
from hcce.experiments.loop import evolve


def test_step_keeps_the_elite_in_their_slots(rng: np.random.Generator) -> None:
    pop = rng.random((10, 4))
    fitness = rng.random(10)
    new = step(np.random.default_rng(0), pop, fitness, np.zeros((10, 0)), coevo.Operators())
    elite = np.argsort(-fitness)[:5]
    np.testing.assert_array_equal(new[elite], pop[elite])
    freed = np.setdiff1d(np.arange(10), elite)
    assert not np.array_equal(new[freed], pop[freed])
    assert np.all((new >= 0) & (new <= 1))


def test_offspring_come_from_the_elite_only() -> None:
    pop = np.repeat(np.arange(6, dtype=float)[:, None] / 10, 3, axis=1)
    fitness = np.array([0.0, 1.0, 0.0, 2.0, 0.0, 3.0])
    ops = coevo.Operators(mutation_prob=0.0)
    new = step(np.random.default_rng(1), pop, fitness, np.zeros((6, 0)), ops)
    assert set(np.unique(new).tolist()) <= {0.1, 0.3, 0.5}


def test_cg_step_never_dangles(rng: np.random.Generator) -> None:
    sizes = np.array([3, 1, 7])
    pop = rng.integers(0, sizes[None, :], size=(20, 3))
    for i in range(30):
        fitness = rng.random(20)
        ops = coevo.Operators(mutation_prob=0.5)
        pop = step(np.random.default_rng(i), pop, fitness, np.zeros((20, 0)), ops, sizes)
        assert np.all((pop >= 0) & (pop < sizes[None, :]))
    assert np.all(pop[:, 1] == 0)


def test_secondary_breaks_fitness_ties_then_lower_id() -> None:
    fitness = np.array([0.0, 0.0, 0.5, 0.0])
    secondary = np.array([[0.1, 9.0], [0.3, 0.0], [0.0, 0.0], [0.3, 1.0]])
    assert ranking(fitness, secondary).tolist() == [2, 3, 1, 0]
    assert ranking(np.zeros(3), np.zeros((3, 0))).tolist() == [0, 1, 2]


@pytest.mark.parametrize(
    ("size", "fraction", "keep"),
    [(200, 0.5, 100), (5, 0.5, 3), (1, 0.5, 1), (4, 1.0, 1), (4, 0.0, 4)],
)
def test_n_elite(size: int, fraction: float, keep: int) -> None:
    assert n_elite(size, fraction) == keep


def _frozen_ecosystem(sizes: tuple[int, int, int], seed: int) -> tuple[coevo.Engine, dict]:
    """top{G1{A, B}, G2{C, D}}: G2 frozen as its champion (members C frozen 'one', D frozen
    'population'), A seeded, B fresh."""
    r = np.random.default_rng(seed)
    na, nb, nc = sizes
    sources = {
        "C": r.random((4, 2)),
        "D": r.random((nc, 3)),
        "G2": np.stack([r.integers(0, 4, 5), r.integers(0, nc, 5)], axis=1),
        "A": r.random((na, 2)),
    }
    specs = [
        coevo.cg("top", 6, ["G1", "G2"], fitness={"task": "score"}),
        coevo.cg("G1", 5, ["A", "B"]),
        coevo.cg(
            "G2", None, ["C", "D"], frozen="one", seed_population=sources["G2"], seed_champion=3
        ),
        coevo.ps("A", na, 2, seed_population=sources["A"]),
        coevo.ps("B", nb, 2),
        coevo.ps("C", None, 2, frozen="one", seed_population=sources["C"], seed_champion=1),
        coevo.ps("D", None, 3, frozen="population", seed_population=sources["D"]),
    ]
    return coevo.make_engine(specs), sources


@given(
    sizes=st.tuples(st.integers(1, 6), st.integers(1, 6), st.integers(1, 6)),
    seed=st.integers(0, 2**31),
    n_epochs=st.integers(1, 6),
)
def test_properties_over_epochs(sizes: tuple[int, int, int], seed: int, n_epochs: int) -> None:
    engine, sources = _frozen_ecosystem(sizes, seed)
    h = engine.hierarchy
    dims = {"A": 2, "B": 2, "C": 2, "D": 3}
    evaluate = separable_evaluator(separable_targets(dims, seed % 7), jitter=0.1)
    state = coevo.init(engine, seed)
    champion_genes = sources["G2"][3].copy()
    champion_genes[0] = 0  # C is a population of one: the gene can only be 0
    for _ in range(n_epochs):
        prev = state
        state, _ = coevo.epoch(engine, state, evaluate)
        pops = state.populations
        for s, spec in enumerate(h.specs):  # every CG gene points at an existing slot
            if spec.kind == "cg":
                bound = h.sizes[list(h.members[s])]
                assert np.all((pops[spec.name] >= 0) & (pops[spec.name] < bound[None, :]))
        # frozen species: bit-identical to what they were given
        np.testing.assert_array_equal(pops["C"], sources["C"][1:2])
        np.testing.assert_array_equal(pops["D"], sources["D"])
        np.testing.assert_array_equal(pops["G2"], champion_genes[None, :])
        if prev.epoch > 0:  # the elite of each evolving species survives in its slot
            for name in ("top", "G1", "A", "B"):
                keep = n_elite(len(prev.fitness[name]), 0.5)
                elite = ranking(prev.fitness[name], prev.secondary[name])[:keep]
                np.testing.assert_array_equal(pops[name][elite], prev.populations[name][elite])


def test_frozen_species_bit_identical_after_many_epochs() -> None:
    engine, sources = _frozen_ecosystem((6, 6, 6), 17)
    dims = {"A": 2, "B": 2, "C": 2, "D": 3}
    evaluate = separable_evaluator(separable_targets(dims, 3))
    state, _ = evolve(engine, evaluate, 30, state=coevo.init(engine, 17))
    np.testing.assert_array_equal(state.populations["C"], sources["C"][1:2])
    np.testing.assert_array_equal(state.populations["D"], sources["D"])
    assert state.populations["G2"].tolist() == [[0, int(sources["G2"][3, 1])]]
    assert not np.array_equal(state.populations["A"], sources["A"])  # the seeded one evolved
