"""Data-only ecosystem state: round trip, exact resume, seeding, checkpoint validation."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from hcce import coevo
from hcce.coevo import CheckpointError, SeedError
from hcce.coevo.toys import separable_evaluator, separable_targets
from hcce.experiments.loop import evolve

DIMS = {"A": 3, "B": 2, "C": 4}


def _species(**top_kw) -> list:
    return [
        coevo.cg("top", 9, ["G1", "G2"], fitness={"task": "score"}, **top_kw),
        coevo.cg("G1", 8, ["A", "B"], secondary={"task": ["part_A + part_B", "part_A"]}),
        coevo.cg("G2", 6, ["C"]),
        coevo.ps("A", 10, 3),
        coevo.ps("B", 7, 2),
        coevo.ps("C", 5, 4, fitness={"task": "part_C"}),
    ]


def _engine(coverage: str = "best") -> coevo.Engine:
    return coevo.make_engine(_species(), coevo.EngineConfig(coverage=coverage))  # type: ignore[arg-type]


EVALUATE = separable_evaluator(separable_targets(DIMS, 4), jitter=0.2)


def _save_load(engine: coevo.Engine, state: coevo.EcoState) -> coevo.EcoState:
    """Through real .npz bytes and JSON text, as the run store will do."""
    arrays, meta = coevo.to_data(engine.hierarchy, state)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf) as npz:
        loaded = {k: npz[k] for k in npz.files}
    return coevo.from_data(engine.hierarchy, loaded, json.loads(json.dumps(meta)))


def _assert_same(a: coevo.EcoState, b: coevo.EcoState) -> None:
    assert (a.seed, a.epoch) == (b.seed, b.epoch)
    for table in ("populations", "fitness", "secondary"):
        ta, tb = getattr(a, table), getattr(b, table)
        assert list(ta) == list(tb)
        for name in ta:
            assert ta[name].dtype == tb[name].dtype
            np.testing.assert_array_equal(ta[name], tb[name])
    np.testing.assert_array_equal(a.best_assembly, b.best_assembly)
    np.testing.assert_equal(a.best_score, b.best_score)


@pytest.mark.parametrize("epochs", [0, 3])
def test_round_trip(epochs: int) -> None:
    engine = _engine()
    state, _ = evolve(engine, EVALUATE, epochs, state=coevo.init(engine, 8))
    _assert_same(_save_load(engine, state), state)
    arrays, meta = coevo.to_data(engine.hierarchy, state)
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    assert meta["format"] == "hcce.coevo.ecosystem" and meta["epoch"] == epochs


@pytest.mark.parametrize("coverage", ["best", "random"])
def test_resume_equals_uninterrupted_run(coverage: str) -> None:
    engine = _engine(coverage)
    straight, logs = evolve(engine, EVALUATE, 7, state=coevo.init(engine, 21))
    half, first = evolve(engine, EVALUATE, 3, state=coevo.init(engine, 21))
    resumed, second = evolve(engine, EVALUATE, 7, state=_save_load(engine, half))
    _assert_same(resumed, straight)
    assert first + second == logs


def test_state_arrays_are_read_only() -> None:
    engine = _engine()
    state = coevo.init(engine, 0)
    with pytest.raises(ValueError, match="read-only"):
        state.populations["A"][0, 0] = 0.5


def _tamper(engine, state, key, fn):
    arrays, meta = coevo.to_data(engine.hierarchy, state)
    arrays[key] = fn(arrays[key].copy())
    return arrays, meta


def test_checkpoint_errors_name_the_culprit() -> None:
    engine = _engine()
    state, _ = evolve(engine, EVALUATE, 1, state=coevo.init(engine, 1))
    h = engine.hierarchy

    def bump(a):
        a[4, 1] = 7  # B has 7 individuals: ID 7 dangles
        return a

    arrays, meta = _tamper(engine, state, "population/G1", bump)
    with pytest.raises(CheckpointError) as err:
        coevo.from_data(h, arrays, meta)
    assert str(err.value) == (
        "checkpoint CG 'G1', individual 4: gene for member 'B' holds ID 7, outside 0..6"
    )
    arrays, meta = _tamper(engine, state, "population/A", lambda a: a[:5])
    with pytest.raises(CheckpointError, match="population 'A' has shape"):
        coevo.from_data(h, arrays, meta)
    arrays, meta = coevo.to_data(h, state)
    del arrays["fitness/C"]
    with pytest.raises(CheckpointError, match="lacks array 'fitness/C'"):
        coevo.from_data(h, arrays, meta)
    arrays, meta = coevo.to_data(h, state)
    next(d for d in meta["species"] if d["name"] == "A")["size"] = 11
    with pytest.raises(CheckpointError, match="species 'A': size is 11, engine has 10"):
        coevo.from_data(h, arrays, meta)
    arrays, meta = _tamper(engine, state, "best_assembly", lambda a: a + 100)
    with pytest.raises(CheckpointError, match="best assembly: ID 100 of species 'top'"):
        coevo.from_data(h, arrays, meta)
    arrays, meta = _tamper(engine, state, "secondary/A", lambda a: a[:, :1])
    with pytest.raises(CheckpointError, match="array 'secondary/A' has shape"):
        coevo.from_data(h, arrays, meta)
    with pytest.raises(CheckpointError, match="format"):
        coevo.from_data(h, arrays, {**meta, "format_version": 99})
    other = coevo.make_engine([*_species()[:5], coevo.ps("C", 5, 4, fitness={"task": "part_C"})])
    coevo.from_data(other.hierarchy, *coevo.to_data(h, state))  # same shape: fine


def test_frozen_species_must_match_its_source_on_load() -> None:
    src = np.random.default_rng(0).random((5, 4))
    specs = _species()
    specs[5] = coevo.ps("C", None, 4, frozen="population", seed_population=src)
    engine = coevo.make_engine(specs)
    state = coevo.init(engine, 0)
    arrays, meta = _tamper(engine, state, "population/C", lambda a: a * 0.5)
    with pytest.raises(CheckpointError, match="frozen species 'C' differs from its source"):
        coevo.from_data(engine.hierarchy, arrays, meta)


def test_seeded_species_start_from_their_source_and_evolve() -> None:
    rng = np.random.default_rng(3)
    seed_a = rng.random((10, 3))
    specs = _species()
    specs[3] = coevo.ps("A", 10, 3, seed_population=seed_a)
    engine = coevo.make_engine(specs)
    state = coevo.init(engine, 0)
    np.testing.assert_array_equal(state.populations["A"], seed_a)
    state, _ = evolve(engine, EVALUATE, 3, state=state)
    assert not np.array_equal(state.populations["A"], seed_a)


def test_seeded_cg_whose_members_grew() -> None:
    """docs/model.md §6: genes of the members that existed are copied by name, new ones random."""
    old = np.array([[4, 1], [0, 2], [6, 9], [3, 3], [2, 1], [1, 0], [5, 2], [6, 1]])
    specs = _species()
    specs[1] = coevo.cg("G1", 8, ["A", "B", "D"], seed_population=old, seed_members=("B", "A"))
    specs.append(coevo.ps("D", 4, 1))
    engine = coevo.make_engine(specs)
    g1 = coevo.init(engine, 0).populations["G1"]
    np.testing.assert_array_equal(g1[:, 0], old[:, 1])  # A's genes from the seed's 2nd column
    np.testing.assert_array_equal(g1[:, 1], old[:, 0])  # B's from the 1st
    assert np.all((g1[:, 2] >= 0) & (g1[:, 2] < 4)) and len(np.unique(g1[:, 2])) > 1
    # a seed gene outside the member's population is refused, naming it
    bad = old.copy()
    bad[2, 0] = 7
    specs[1] = coevo.cg("G1", 8, ["A", "B", "D"], seed_population=bad, seed_members=("B", "A"))
    with pytest.raises(SeedError) as err:
        coevo.init(coevo.make_engine(specs), 0)
    assert str(err.value) == (
        "species 'G1': seed gene for member 'B' holds ID 7, outside its population of 7"
    )


def test_seeded_cg_that_dropped_a_member() -> None:
    """redesign-pm's CG2: the seed's genes for a member the CG no longer has are left out."""
    old = np.array([[4, 9, 1], [0, 9, 2], [6, 9, 4], [3, 9, 3]])
    specs = _species()
    specs[1] = coevo.cg("G1", 4, ["A", "B"], seed_population=old, seed_members=("B", "X", "A"))
    g1 = coevo.init(coevo.make_engine(specs), 0).populations["G1"]
    np.testing.assert_array_equal(g1, old[:, [2, 0]])


def test_seeded_genome_length_mismatch() -> None:
    with pytest.raises(SeedError, match="species 'A': seed genome length 2 does not match"):
        coevo.ps("A", 10, 3, seed_population=np.zeros((10, 2)))
