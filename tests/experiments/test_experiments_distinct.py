"""Assemblies of one decoded network are evaluated once: the digests against a row-by-row
oracle, genes that cannot change a network (a rule gene inside its bin, a terminal off the
plane) against genes that do, and the measures of merged rows equal bit for bit."""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np
import pytest

from experiment_cases import STAGE_1
from hcce import coevo
from hcce.experiments.evaluator import Evaluator, distinct_networks, network_digests
from hcce.experiments.loop import evolve
from hcce.experiments.runner import prepare
from hcce.experiments.spec import experiment_from_text
from hcce.neural.native import available, native_params
from hcce.neural.native.build import vector_width
from hcce.neural.params import build_params

RULE_GENES = [6 + 4 * s for s in range(6)]  # a cortical genome's per-set rule genes


def _batch(exp, k: int, seed: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {n: rng.uniform(size=(k, d)) for n, d in exp.model.genome_lengths().items()}


def _same_network_twins(exp) -> dict[str, np.ndarray]:
    """Rows 1 and 3 are row 0's network from other genes; row 2 is another network."""
    batch = _batch(exp, 6)
    for g in batch.values():
        g[1:4] = g[0]
    rule = batch["A"][:, RULE_GENES]
    rule[:] = np.floor(10 * rule[0]) / 10 + 0.05  # mid-bin: rule floor(10 g) kept
    rule[1] += 0.04  # still inside each bin
    batch["A"][:, RULE_GENES] = rule
    link = batch["light->A"]  # terminal (x, y) = -0.25 + 1.5 g: g < 1/6 is off the plane
    link[0, :2] = [0.01, 0.5]
    link[1, :2] = [0.01, 0.5]
    link[2, :2] = [0.50, 0.5]  # on the plane: light reaches A through one more terminal
    link[3, :2] = [0.10, 0.9]  # off the plane too, elsewhere
    return batch


def test_digests_equal_exactly_where_the_decoded_networks_are_equal() -> None:
    exp = experiment_from_text(STAGE_1, "s1")
    batch = _same_network_twins(exp)
    digests = network_digests(exp.model, batch, rows=4)  # two pieces, as in a big batch

    def leaves(i: int, **kw) -> list[bytes]:  # oracle: one assembly decoded on its own
        one = build_params(exp.model, {n: g[i : i + 1] for n, g in batch.items()}, **kw)
        return [np.asarray(x).tobytes() for x in jax.tree.leaves(one)]

    exact = [leaves(i, dtype=np.float64, host=True) for i in range(6)]
    run = [leaves(i) for i in range(6)]  # what the rollout gets
    for i in range(6):
        for j in range(6):
            assert (digests[i] == digests[j]) == (exact[i] == exact[j]), (i, j)
            assert digests[i] != digests[j] or run[i] == run[j], (i, j)
    assert digests[0] == digests[1] == digests[3] != digests[2]
    assert not np.array_equal(batch["A"][0], batch["A"][1])  # the genes did differ
    keep, expand = distinct_networks(exp.model, batch)
    assert keep.tolist() == [0, 2, 4, 5] and expand.tolist() == [0, 0, 1, 0, 2, 3]


def test_one_network_has_one_set_of_measures() -> None:
    """The claim that makes merging exact: rows of one network evaluate to the same bits."""
    exp = experiment_from_text(STAGE_1, "s1")
    batch = _same_network_twins(exp)
    pad = {n: np.concatenate([g, g[:2]]) for n, g in batch.items()}  # the chunk's 8 rows
    out = Evaluator(exp, "jax", lifetimes=2)(pad, jax.random.key(5))["ss"]
    for m, v in out.items():
        assert v[0] == v[1] == v[3], m
    assert any(v[0] != v[2] for v in out.values())


@pytest.mark.parametrize("backend", ["jax", "native"])
def test_a_rows_measures_do_not_depend_on_its_neighbours(backend: str) -> None:
    """What merging rests on: an assembly's measures are the same bits whichever chunk (and
    row of it) it is evaluated in. Two chunks of 8 share rows 0-3 (at other positions), the
    rest are other assemblies; every shared row's measures are equal."""
    if backend == "native" and not available()[0]:
        pytest.skip(f"native kernel unavailable: {available()[1]}")
    exp = experiment_from_text(STAGE_1, "s1")
    pool = _batch(exp, 12, seed=8)
    for g in pool.values():  # one connectivity for all (so the kernel's group path runs) ...
        g[:] = g[0]
    tuned = [7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, *range(30, 36)]  # eta, w0, alpha..
    pool["A"][:, tuned] = np.random.default_rng(9).uniform(size=(12, len(tuned)))  # ... differ
    first, second = np.arange(8), np.array([9, 3, 10, 0, 2, 11, 1, 8])
    evaluate = Evaluator(exp, backend, lifetimes=2)
    key = jax.random.key(2)
    a, b = ({n: g[rows] for n, g in pool.items()} for rows in (first, second))
    if backend == "native" and vector_width() <= 8:
        modes = native_params(build_params(exp.model, a)).modes
        assert np.asarray(modes).all()  # every group of the chunk took the group path
    out_a, out_b = evaluate(a, key)["ss"], evaluate(b, key)["ss"]
    for m in out_a:
        for row in range(4):
            i, j = row, int(np.flatnonzero(second == row)[0])
            assert out_a[m][i].tobytes() == out_b[m][j].tobytes(), (m, row)
    assert any(len(set(v.tolist())) > 1 for v in out_a.values())  # rows do differ


def test_one_agents_parameters_are_those_of_the_whole_network() -> None:
    """What digesting agent by agent rests on: an agent decoded alone is that agent of the
    network decoded whole, bit for bit."""
    exp = experiment_from_text(STAGE_1, "s1")
    batch = _batch(exp, 5, seed=4)
    whole = build_params(exp.model, batch, np.float64, host=True)
    for agent in whole.agents:
        alone = build_params(exp.model, batch, np.float64, host=True, only=(agent,))
        assert list(alone.agents) == [agent]
        for x, y in zip(
            jax.tree.leaves(alone.agents[agent]), jax.tree.leaves(whole.agents[agent]), strict=True
        ):
            assert x.tobytes() == y.tobytes()


def test_evolution_with_merged_networks_is_evolution_without() -> None:
    """The claim itself, on a tiny experiment's first epochs: with and without merging, the
    same populations, fitness, secondary scores and logs (but for what was run)."""
    exp = experiment_from_text(STAGE_1.replace("epochs = 2", "epochs = 3"), "s1")
    setup = prepare(exp, {}, "jax")
    start = coevo.init(setup.engine, 6)
    pops = dict(start.populations)
    for name in exp.model.genome_lengths():  # every PS species: one network, many genomes
        g = np.array(pops[name])
        g[:] = g[0]
        if name in ("A", "SC"):  # cortical: rule genes spread inside their bins
            mid = np.floor(10 * g[0, RULE_GENES]) / 10 + 0.05
            g[:, RULE_GENES] = mid + 0.004 * np.arange(len(g))[:, None]
        pops[name] = g
    start = dataclasses.replace(start, populations=pops)
    merge = functools.partial(distinct_networks, exp.model)
    ref, ref_logs = evolve(setup.engine, setup.evaluator, 3, state=start)
    new, logs = evolve(setup.engine, setup.evaluator, 3, state=start, distinct=merge)
    for name in ref.populations:
        for field in ("populations", "fitness", "secondary"):
            a, b = getattr(ref, field)[name], getattr(new, field)[name]
            assert a.tobytes() == b.tobytes(), (field, name)
    strip = lambda log: {k: v for k, v in log.items() if k != "n_evaluated"}  # noqa: E731
    assert [strip(x) for x in logs] == [strip(x) for x in ref_logs]
    assert logs[0]["n_evaluated"] == 1 < ref_logs[0]["n_evaluated"]  # epoch 0: one network
