"""The epoch (ask, tell) and the loop end to end: it optimises, it is deterministic, its keys
are those of docs/coevo.md."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from hcce import coevo
from hcce.coevo import assembly, keys
from hcce.coevo.engine import species_stats
from hcce.coevo.toys import separable_evaluator, separable_targets
from hcce.experiments.loop import evolve

DIMS = {"A": 3, "B": 3, "C": 3}


def toy_species(n_ps: int = 30, n_cg: int = 30, n_top: int = 40, **ps_kw) -> list:
    """3 PS species under 2 CGs and a top CG; every species maximises the whole score."""
    return [
        coevo.cg("top", n_top, ["G1", "G2"], fitness={"task": "score"}),
        coevo.cg("G1", n_cg, ["A", "B"]),
        coevo.cg("G2", n_cg, ["C"]),
        *(coevo.ps(n, n_ps, d, **ps_kw) for n, d in DIMS.items()),
    ]


@pytest.mark.parametrize("seed", range(5))
def test_solves_the_decomposable_toy_problem(seed: int) -> None:
    """The optimum is 1 (every PS genome at its target); reach it within 1e-3 in 40 epochs."""
    engine = coevo.make_engine(toy_species())
    evaluate = separable_evaluator(separable_targets(DIMS, seed))
    state = coevo.init(engine, seed)
    state, logs = evolve(engine, evaluate, 40, state=state)
    best = [log["best_score"] for log in logs]
    assert best[-1] >= 1.0 - 1e-3, best[::5]
    assert best[0] < 0.99  # the problem is not trivially solved by the random start
    champion = coevo.select_champion(engine, state, evaluate, n_lifetimes=2)
    assert champion.score >= 1.0 - 1e-3


def test_variation_matters() -> None:
    """Control for the test above: without crossover and mutation nothing new appears and
    the best score stalls below the optimum."""
    frozen_ops = coevo.Operators(crossover_prob=0.0, mutation_prob=0.0)
    specs = toy_species(operators=frozen_ops)
    engine = coevo.make_engine(specs)
    evaluate = separable_evaluator(separable_targets(DIMS, 0))
    _, logs = evolve(engine, evaluate, 15, state=coevo.init(engine, 0))
    assert logs[-1]["best_score"] < 1.0 - 1e-3


def _run(chunk_size: int | None, n_epochs: int = 5, seed: int = 3, coverage: str = "best"):
    cfg = coevo.EngineConfig(chunk_size=chunk_size, coverage=coverage)  # type: ignore[arg-type]
    engine = coevo.make_engine(toy_species(n_ps=12, n_cg=10, n_top=9), cfg)
    evaluate = separable_evaluator(separable_targets(DIMS, 1), jitter=0.05)
    return evolve(engine, evaluate, n_epochs, state=coevo.init(engine, seed))


@pytest.mark.parametrize("coverage", ["best", "random", "none"])
def test_same_seed_same_populations_whatever_the_chunk_size(coverage: str) -> None:
    ref, ref_logs = _run(None, coverage=coverage)
    for chunk in (3, 7, 64):
        state, logs = _run(chunk, coverage=coverage)
        for name in ref.populations:
            np.testing.assert_array_equal(state.populations[name], ref.populations[name])
            np.testing.assert_array_equal(state.fitness[name], ref.fitness[name])
        assert logs == ref_logs
    other, _ = _run(None, seed=4, coverage=coverage)
    assert not np.array_equal(other.populations["A"], ref.populations["A"])


def test_ask_then_tell_is_the_epoch_whoever_evaluates() -> None:
    """A caller's own loop (ask, evaluate the batch its own way, tell) gives what ``epoch``
    gives: here the batch is evaluated one assembly at a time, in reverse order."""
    engine = coevo.make_engine(toy_species(n_ps=12, n_cg=10, n_top=9))
    evaluate = separable_evaluator(separable_targets(DIMS, 1), jitter=0.05)
    ref, ref_logs = evolve(engine, evaluate, 4, seed=3)
    state, logs = coevo.init(engine, 3), []
    while state.epoch < 4:
        asked = coevo.ask(engine, state)
        rows = [
            evaluate({n: g[k : k + 1] for n, g in asked.batch.items()}, asked.key)
            for k in reversed(range(asked.size))
        ][::-1]
        measures = {
            "task": {m: np.concatenate([r["task"][m] for r in rows]) for m in rows[0]["task"]}
        }
        state, log = coevo.tell(engine, state, asked, measures)
        logs.append(log)
    assert logs == ref_logs
    for name in ref.populations:
        np.testing.assert_array_equal(state.populations[name], ref.populations[name])
        np.testing.assert_array_equal(state.fitness[name], ref.fitness[name])


def test_tell_refuses_measures_of_another_epoch_or_size() -> None:
    engine = coevo.make_engine(toy_species(n_ps=12, n_cg=10, n_top=9))
    evaluate = separable_evaluator(separable_targets(DIMS, 1))
    state = coevo.init(engine, 0)
    asked = coevo.ask(engine, state)
    measures = evaluate(asked.batch, asked.key)
    later, _ = coevo.tell(engine, state, asked, measures)
    with pytest.raises(coevo.EvaluationError, match="asked for epoch 0, the state is at epoch 1"):
        coevo.tell(engine, later, asked, measures)
    short = {"task": {"score": measures["task"]["score"][:-1]}}
    with pytest.raises(coevo.EvaluationError, match="expected"):
        coevo.tell(engine, state, asked, short)


def test_chunks_are_padded_to_the_fixed_shape_and_share_the_epoch_key() -> None:
    seen: list[tuple[int, tuple]] = []
    inner = separable_evaluator(separable_targets(DIMS, 1))

    def evaluate(batch, key):
        seen.append((len(batch["A"]), keys.key_words(key)))
        return inner(batch, key)

    engine = coevo.make_engine(toy_species(12, 10, 9), coevo.EngineConfig(chunk_size=7))
    _, logs = evolve(engine, evaluate, 2, state=coevo.init(engine, 11))
    assert {n for n, _ in seen} == {7}
    per_epoch = [-(-log["n_evaluated"] // 7) for log in logs]
    first, second = seen[: per_epoch[0]], seen[per_epoch[0] :]
    assert len(second) == per_epoch[1]
    assert {k for _, k in first} == {keys.key_words(keys.evaluation_key(11, 0))}
    assert {k for _, k in second} == {keys.key_words(keys.evaluation_key(11, 1))}


def test_champion_is_chosen_on_fresh_keys() -> None:
    used: list[tuple] = []

    def noisy(batch, key):
        used.append(keys.key_words(key))
        u = jax.random.uniform(key, (len(batch["A"]),))  # per-row luck, new every lifetime
        base = separable_evaluator(separable_targets(DIMS, 2))(batch, key)["task"]["score"]
        return {"task": {"score": base + 0.1 * np.asarray(u)}}

    engine = coevo.make_engine(toy_species(12, 10, 9))
    state, _ = evolve(engine, noisy, 3, state=coevo.init(engine, 5))
    epoch_keys = set(used)
    used.clear()
    champ = coevo.select_champion(engine, state, noisy, n_candidates=4, n_lifetimes=6)
    assert len(used) == 6 and not set(used) & epoch_keys
    assert set(used) == {keys.key_words(keys.champion_key(5, lt)) for lt in range(6)}
    assert 1 <= len(champ.candidate_ids) <= 4 and champ.candidate_ids.shape[1] == 6
    ps_cols = champ.candidate_ids[:, engine.hierarchy.ps]
    assert len({tuple(r) for r in ps_cols}) == len(ps_cols)  # distinct assemblies
    assert champ.score == pytest.approx(float(np.mean(champ.lifetime_scores)))
    assert champ.score == pytest.approx(float(np.max(champ.candidate_scores)))
    # the champion's genomes are the ones its IDs name
    for name, i in champ.ids.items():
        np.testing.assert_array_equal(champ.genomes[name], state.populations[name][i])
    with pytest.raises(coevo.CoevoError, match="evaluated state"):
        coevo.select_champion(engine, coevo.init(engine, 5), noisy)


def test_species_stats_oracle() -> None:
    engine = coevo.make_engine(
        [
            coevo.cg("top", 3, ["A", "B"], fitness={"t": "m"}),
            coevo.ps("A", 2, 2),
            coevo.ps("B", 4, 1),
        ]
    )
    top = np.array([[0, 3], [0, 1], [1, 3]])
    a = np.array([[0.0, 1.0], [1.0, 1.0]])
    b = np.array([[0.5], [0.5], [0.5], [0.5]])
    fit = [np.array([0.1, 0.5, 0.3]), np.array([0.0, 1.0]), np.array([0.0, 0.2, 0.4, 1.0])]
    stats = species_stats(engine.hierarchy, [top, a, b], fit)
    assert stats["top"] == {
        "best": 0.5,
        "mean": pytest.approx(0.3),
        "median": 0.3,
        "diversity": pytest.approx((2 + 2) / 2),
        "used_ids": None,
    }
    assert stats["A"]["diversity"] == pytest.approx((0.5 + 0.0) / 2)
    assert stats["A"]["used_ids"] == 2 and stats["B"]["used_ids"] == 2
    assert stats["B"]["median"] == pytest.approx(0.3) and stats["B"]["diversity"] == 0.0


def test_epoch_log_is_plain_data() -> None:
    import json

    _, logs = _run(None, n_epochs=2)
    text = json.dumps(logs)
    assert json.loads(text) == logs
    assert set(logs[0]["species"]) == {"top", "G1", "A", "B", "G2", "C"}


def test_champion_ranks_by_the_mean_over_lifetimes_not_one_draw() -> None:
    """Candidate top0 is lucky in one lifetime (1, 0, 0); top1 is steady (0.5, 0.5, 0.5)."""
    specs = [
        coevo.cg("top", 2, ["A"], fitness={"t": "m"}, seed_population=np.array([[0], [1]])),
        coevo.ps("A", 2, 1, seed_population=np.array([[0.0], [1.0]])),
    ]
    engine = coevo.make_engine(specs, coevo.EngineConfig(coverage="none"))
    lifetime_of = {keys.key_words(keys.champion_key(9, lt)): lt for lt in range(3)}
    table = {0: ([1.0, 0.0, 0.0]), 1: ([0.5, 0.5, 0.5])}

    def evaluate(batch, key):
        lt = lifetime_of.get(keys.key_words(key))
        ids = batch["A"][:, 0].astype(int)
        if lt is None:  # an epoch: top0 looks best
            return {"t": {"m": np.where(ids == 0, 0.9, 0.4)}}
        return {"t": {"m": np.array([table[i][lt] for i in ids])}}

    state, _ = evolve(engine, evaluate, 1, state=coevo.init(engine, 9))
    assert state.fitness["top"].tolist() == [0.9, 0.4]
    champ = coevo.select_champion(engine, state, evaluate, n_lifetimes=3)
    assert champ.ids == {"top": 1, "A": 1}
    np.testing.assert_allclose(champ.candidate_scores, [1 / 3, 0.5])
    np.testing.assert_allclose(champ.lifetime_scores, [0.5, 0.5, 0.5])


def test_declaration_order_changes_nothing() -> None:
    """RNG branches are by species name, so reordering the declaration gives the same run."""
    evaluate = separable_evaluator(separable_targets(DIMS, 1), jitter=0.05)
    a = coevo.make_engine(toy_species(12, 10, 9))
    b = coevo.make_engine(list(reversed(toy_species(12, 10, 9))))
    sa, la = evolve(a, evaluate, 4, state=coevo.init(a, 2))
    sb, lb = evolve(b, evaluate, 4, state=coevo.init(b, 2))
    assert la == lb
    for name in sa.populations:
        np.testing.assert_array_equal(sa.populations[name], sb.populations[name])


def test_distinct_genomes_against_a_plain_dict() -> None:
    """Oracle: a dict from each row's bytes to the first row that had them."""
    rng = np.random.default_rng(0)
    a = rng.integers(0, 3, size=(40, 2)).astype(np.float32)  # many repeats
    b = rng.integers(0, 2, size=(40, 1)).astype(np.float64)
    a[5] = [-0.0, 1.0]
    a[6] = [0.0, 1.0]  # equal to row 5 by value, not by bytes: kept apart
    b[5] = b[6] = 0.0
    keep, expand = assembly.distinct_genomes({"B": b, "A": a})
    first: dict[bytes, int] = {}
    for r in range(40):
        first.setdefault(a[r].tobytes() + b[r].tobytes(), r)
    assert keep.tolist() == sorted(first.values())  # first appearances, in batch order
    for r in range(40):
        assert keep[expand[r]] == first[a[r].tobytes() + b[r].tobytes()]
    assert expand[5] != expand[6]


def test_identical_genomes_of_distinct_ids_are_evaluated_once() -> None:
    """Individuals of one species with the same genome: assemblies that differ only there
    are one evaluation, and every fitness and log entry is what evaluating each
    ID-distinct assembly on its own gives."""
    engine = coevo.make_engine(toy_species(n_ps=12, n_cg=10, n_top=9))
    state = coevo.init(engine, 5)
    pops = dict(state.populations)
    clones = np.array(pops["A"])
    clones[1:] = clones[0]  # every A is a copy of A0: its coverage rows are one genome
    state = dataclasses.replace(state, populations={**pops, "A": clones})
    calls: list[int] = []
    inner = separable_evaluator(separable_targets(DIMS, 1))

    def evaluate(batch, key):
        calls.append(len(batch["A"]))
        return inner(batch, key)

    asked = coevo.ask(engine, state)
    assert asked.size < asked.assemblies.n_unique  # the clones did merge assemblies
    new, log = coevo.tell(engine, state, asked, evaluate(asked.batch, asked.key))
    assert calls == [asked.size] and log["n_evaluated"] == asked.size
    assert log["n_evaluations"] == asked.assemblies.n_unique  # the method's count, as before
    h = engine.hierarchy
    everyone = assembly.batch(h, asked.populations, asked.assemblies.unique)
    plain = dataclasses.replace(asked, batch=everyone, expand=np.arange(asked.assemblies.n_unique))
    ref, ref_log = coevo.tell(engine, state, plain, inner(everyone, asked.key))
    assert {k: v for k, v in log.items() if k != "n_evaluated"} == {
        k: v for k, v in ref_log.items() if k != "n_evaluated"
    }
    for name in ref.fitness:
        np.testing.assert_array_equal(new.fitness[name], ref.fitness[name])
        np.testing.assert_array_equal(new.secondary[name], ref.secondary[name])
