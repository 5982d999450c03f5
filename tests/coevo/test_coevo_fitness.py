"""eq. (1)-(2) against hand-computed oracles, de-duplication and coverage memberships."""

from __future__ import annotations

import numpy as np
import pytest

from hcce import coevo
from hcce.coevo import assembly
from hcce.coevo.fitness import max_prod

# PS genomes are one gene each; the value names the individual (A0 = 0.1, A1 = 0.2, ...).
A = np.array([[0.1], [0.2], [0.3]])
B = np.array([[0.5], [0.6]])
C = np.array([[0.7], [0.8]])
# (A, B, C) genome values -> (OS measure, SS measure) of that assembly.
TABLE = {
    (0.1, 0.5, 0.7): (0.9, 0.2),  # top0 = top3
    (0.2, 0.5, 0.7): (0.3, 0.4),  # top1
    (0.1, 0.5, 0.8): (0.1, 0.8),  # top2
    (0.3, 0.6, 0.7): (1.0, 1.0),  # the coverage assembly of G1_2 (base: the top1 row)
    (0.3, 0.6, 0.8): (1.0, 1.0),
}


def _species(g1_rows: list, coverage_c: bool = False) -> list[coevo.SpeciesSpec]:
    g1 = np.array(g1_rows)
    top = np.array([[0, 0], [1, 0], [0, 1], [0, 0]])
    return [
        coevo.cg("top", 4, ["G1", "C"], fitness={"OS": "m", "SS": "m"}, seed_population=top),
        coevo.cg("G1", len(g1), ["A", "B"], seed_population=g1),
        coevo.ps("A", 3, 1, seed_population=A),
        coevo.ps("B", 2, 1, seed_population=B),
        coevo.ps("C", 2, 1, seed_population=C),
    ]


class Recorder:
    """A lookup-table evaluator that records every assembly it is asked for."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __call__(self, batch: dict, key) -> dict:
        rows = [
            tuple(round(float(batch[n][k, 0]), 6) for n in "ABC") for k in range(len(batch["A"]))
        ]
        self.calls += rows
        os_, ss = np.array([TABLE[r] for r in rows]).T
        return {"OS": {"m": os_}, "SS": {"m": ss}}


def test_max_prod_oracle() -> None:
    # individual 0: two memberships whose OS and SS maxima come from different assemblies;
    # individual 1: one membership; individual 2: none.
    ids = np.array([0, 0, 1])
    values = np.array([[0.9, 0.2], [0.1, 0.8], [0.3, 0.4]])
    f, member = max_prod(ids, values, 3)
    np.testing.assert_allclose(f, [0.9 * 0.8, 0.3 * 0.4, 0.0])
    assert member.tolist() == [True, True, False]
    # prod_t max_k is not max_k prod_t:
    assert f[0] == pytest.approx(0.72) and max(0.9 * 0.2, 0.1 * 0.8) == pytest.approx(0.18)


def test_hand_computed_fitness_no_coverage() -> None:
    engine = coevo.make_engine(_species([[0, 0], [1, 0]]), coevo.EngineConfig(coverage="none"))
    ev = Recorder()
    state, log = coevo.epoch(engine, coevo.init(engine, 0), ev)
    f = {n: state.fitness[n].tolist() for n in engine.names}
    approx = pytest.approx
    assert f["top"] == approx([0.18, 0.12, 0.08, 0.18])  # top3 duplicates top0
    assert f["G1"] == approx([0.9 * 0.8, 0.12])  # rows 0, 2: OS from row 0, SS from row 2
    assert f["A"] == approx([0.72, 0.12, 0.0])  # A2 is in no assembly
    assert f["B"] == approx([0.9 * 0.8, 0.0])  # B0 in every row; B1 in none
    assert f["C"] == approx([0.9 * 0.4, 0.08])  # C0: OS from top0, SS from top1
    # The log carries each task's eq. (2) maxima beside eq. (1)'s product.
    g1 = log["species"]["G1"]
    assert g1["best"] == approx(0.72)
    assert g1["tasks"]["OS"]["best"] == approx(0.9) and g1["tasks"]["SS"]["best"] == approx(0.8)
    assert log["species"]["A"]["tasks"]["OS"]["median"] == approx(0.3)  # A: 0.9, 0.3, 0
    # 4 top rows, 3 distinct assemblies, each evaluated once.
    assert sorted(ev.calls) == sorted(set(ev.calls)) and len(ev.calls) == 3
    assert log["n_assemblies"] == 4 and log["n_evaluations"] == 3 and log["n_coverage"] == 0
    assert log["best_score"] == approx(0.18)
    assert state.best_assembly.tolist() == [0, 0, 0, 0, 0]


def test_coverage_credits_only_the_substituted_subtree() -> None:
    """G1_2 = (A2, B1) is used by no top individual: it is evaluated in the best assembly
    with its whole subtree substituted, and that row credits G1_2, A2 and B1 -- never the
    cooperators (top, C) it borrowed from the base."""
    specs = _species([[0, 0], [1, 0], [2, 1]])
    engine = coevo.make_engine(specs, coevo.EngineConfig(coverage="best"))
    h = engine.hierarchy
    state = coevo.init(engine, 0)
    pops = [np.asarray(state.populations[n]) for n in h.names]
    base = np.array([1, 1, 1, 0, 0])  # the top1 row as the previous epoch's best
    asm = assembly.build(h, pops, "best", base, ())
    assert asm.n_top == 4 and asm.n_rows == 5  # A and B are covered by G1_2's subtree
    assert asm.ids[4].tolist() == [1, 2, 2, 1, 0]  # top1's slot and C0 from the base
    assert asm.root[4] == h.index["G1"]

    # End to end through the engine: an unvaried state whose best assembly is that base.
    state = coevo.EcoState(
        0, 0, dict(state.populations), dict(state.fitness), dict(state.secondary), base, 0.12
    )
    ev = Recorder()
    new, log = coevo.epoch(engine, state, ev)
    f = {n: new.fitness[n].tolist() for n in engine.names}
    assert f["G1"][2] == pytest.approx(1.0) and f["A"][2] == pytest.approx(1.0)
    assert f["B"][1] == pytest.approx(1.0)
    # Cooperators are not credited: same values as without coverage.
    assert f["top"] == pytest.approx([0.18, 0.12, 0.08, 0.18])
    assert f["C"] == pytest.approx([0.36, 0.08])
    assert log["n_coverage"] == 1


def test_first_epoch_best_coverage_uses_one_random_base() -> None:
    specs = _species([[0, 0], [1, 0], [2, 1]])
    engine = coevo.make_engine(specs, coevo.EngineConfig(coverage="best"))
    h = engine.hierarchy
    pops = [np.asarray(p) for p in coevo.init(engine, 0).populations.values()]
    asm = assembly.build(h, pops, "best", None, (1, 2, 3))
    again = assembly.build(h, pops, "best", None, (1, 2, 3))
    np.testing.assert_array_equal(asm.ids, again.ids)
    cov = asm.ids[asm.n_top :]
    assert len(cov) == 1 and cov[0, h.index["G1"]] == 2
    assert 0 <= cov[0, h.index["top"]] < 4 and 0 <= cov[0, h.index["C"]] < 2


def test_random_coverage_rows_resolve_their_subtree() -> None:
    specs = _species([[0, 0], [1, 0], [2, 1]])
    specs[0] = coevo.cg(
        "top",
        4,
        ["G1", "C"],
        fitness={"OS": "m", "SS": "m"},
        seed_population=np.array([[0, 0], [0, 0], [0, 0], [0, 0]]),
    )
    engine = coevo.make_engine(specs, coevo.EngineConfig(coverage="random"))
    h = engine.hierarchy
    pops = [np.asarray(p) for p in coevo.init(engine, 0).populations.values()]
    asm = assembly.build(h, pops, "random", None, (7,))
    roots = [h.names[r] for r in asm.root[asm.n_top :]]
    # top uses G1_0, C0 only: G1_1, G1_2 covered (their subtrees cover A1, A2, B1), then C1.
    assert roots == ["G1", "G1", "C"]
    g1_rows = asm.ids[asm.n_top : asm.n_top + 2]
    assert g1_rows[:, h.index["G1"]].tolist() == [1, 2]
    assert g1_rows[:, h.index["A"]].tolist() == [1, 2] and g1_rows[:, h.index["B"]].tolist() == [
        0,
        1,
    ]
    assert asm.ids[-1, h.index["C"]] == 1


def test_missing_task_or_bad_shape_is_a_clear_error() -> None:
    engine = coevo.make_engine(_species([[0, 0], [1, 0]]), coevo.EngineConfig(coverage="none"))
    state = coevo.init(engine, 0)
    with pytest.raises(coevo.EvaluationError, match="returned no task 'SS'"):
        coevo.epoch(engine, state, lambda b, k: {"OS": {"m": np.ones(len(b["A"]))}})
    with pytest.raises(coevo.EvaluationError, match="measure 'm' has shape"):
        coevo.epoch(engine, state, lambda b, k: {"OS": {"m": np.ones(1)}, "SS": {"m": np.ones(1)}})
    nan = {"OS": {"m": np.full(3, np.nan)}, "SS": {"m": np.ones(3)}}
    with pytest.raises(coevo.EvaluationError, match=r"species 'top', task 'OS'.*non-finite"):
        coevo.epoch(engine, state, lambda b, k: nan)
