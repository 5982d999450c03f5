"""Several chunks in one call of the native closed loop (env = "native"): the engine's table
equals the one of a call per chunk bit for bit (the tail shorter than a full call, the last
chunk padded), every call dispatched before the first is read (on an accelerator each read
before the next); under the XLA step and with the JAX brain one chunk a call, each chunk's
table that of its own call."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from experiment_cases import STAGE_1
from hcce import coevo
from hcce.coevo.engine import batch_chunks
from hcce.experiments.evaluator import NATIVE_MERGES, Evaluator, backend_evaluator
from hcce.experiments.spec import experiment_from_text
from hcce.neural.native import available
from hcce.parallel.local import LocalBackend

CHUNK = 8


def _batch(exp, k: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    return {n: rng.uniform(size=(k, d)) for n, d in exp.model.genome_lengths().items()}


class _spied:
    """The evaluator, its calls' sizes recorded (its map calls itself through here), and
    when each call's result was read."""

    def __init__(self, evaluator: Evaluator, calls: list) -> None:
        self.evaluator, self.calls, self.events = evaluator, calls, []

    def _dispatch(self, batch, key):
        self.calls.append(len(next(iter(batch.values()))))
        self.events.append("dispatch")
        return self.evaluator._dispatch(batch, key)

    def _collect(self, reduced, k):
        self.events.append("collect")
        return self.evaluator._collect(reduced, k)

    def map(self, chunks, key):
        return Evaluator.map(self, chunks, key)

    def merges(self) -> int:
        return self.evaluator.merges()

    def calls_in_flight(self) -> int:
        return self.in_flight or self.evaluator.calls_in_flight()

    in_flight = None  # a test's override (an accelerator's 1)


def _with_env(env: str):
    base = experiment_from_text(STAGE_1, "s1")
    return dataclasses.replace(base, evaluation=dataclasses.replace(base.evaluation, env=env))


@pytest.mark.skipif(not available(), reason="needs the native kernel")
def test_merged_calls_give_the_table_of_one_call_per_chunk() -> None:
    exp = _with_env("native")
    evaluator = Evaluator(exp, "native", lifetimes=2)
    assert evaluator.merges() == NATIVE_MERGES > 1
    # 6 chunks (the last padded): one call of 4 chunks, then the 2 left one a call
    batch = _batch(exp, CHUNK * (NATIVE_MERGES + 1) + 3)
    key = jax.random.key(4)
    calls = []

    def one_chunk_a_call(chunk, k):  # no map: the engine calls it chunk by chunk
        calls.append(len(next(iter(chunk.values()))))
        return evaluator(chunk, k)

    spied = _spied(evaluator, calls)
    merged = coevo.evaluate_batch(spied, batch, key, CHUNK)
    assert calls == [CHUNK * NATIVE_MERGES, CHUNK, CHUNK]  # the engine did merge them
    # every call dispatched before the first is read (the next one's preparation overlaps
    # the running one)
    assert spied.events == ["dispatch"] * 3 + ["collect"] * 3
    one_at_a_time = _spied(evaluator, [])
    one_at_a_time.in_flight = 1  # as on an accelerator: each call read before the next
    serial = coevo.evaluate_batch(one_at_a_time, batch, key, CHUNK)
    assert one_at_a_time.events == ["dispatch", "collect"] * 3
    calls.clear()
    apart = coevo.evaluate_batch(one_chunk_a_call, batch, key, CHUNK)
    assert calls == [CHUNK] * (NATIVE_MERGES + 2)
    # the path a run takes: the local backend's map is the evaluator's
    backend = LocalBackend(backend_evaluator, exp, "native", 2)
    through = coevo.evaluate_batch(backend, batch, key, CHUNK)
    for task, ms in apart.items():
        for m, v in ms.items():
            assert merged[task][m].shape == v.shape == (len(batch["A"]),)
            assert np.array_equal(merged[task][m], v, equal_nan=True), (task, m)
            assert np.array_equal(through[task][m], v, equal_nan=True), (task, m)
            assert np.array_equal(serial[task][m], v, equal_nan=True), (task, m)
    assert any(np.ptp(v) > 0 for v in apart["ss"].values())  # the assemblies do differ


@pytest.mark.parametrize("brain, env", [("jax", "xla"), ("native", "xla")])
def test_elsewhere_one_chunk_a_call(brain: str, env: str) -> None:
    if brain == "native" and not available():
        pytest.skip("needs the native kernel")
    exp = _with_env(env)
    evaluator = Evaluator(exp, brain, lifetimes=1)
    assert evaluator.merges() == 1
    batch = _batch(exp, 2 * CHUNK)
    chunks = batch_chunks(batch, CHUNK)
    seen = []
    real = Evaluator._dispatch

    def spy(self, chunk, key):
        seen.append(len(next(iter(chunk.values()))))
        return real(self, chunk, key)

    try:
        Evaluator._dispatch = spy
        mapped = evaluator.map(chunks, jax.random.key(0))
    finally:
        Evaluator._dispatch = real
    assert seen == [CHUNK, CHUNK]
    for chunk, got in zip(chunks, mapped, strict=True):  # each the table of its own call
        want = evaluator(chunk, jax.random.key(0))
        for task, ms in want.items():
            for m, v in ms.items():
                assert np.array_equal(got[task][m], v, equal_nan=True), (task, m)
