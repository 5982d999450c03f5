"""Sums whose order is fixed by construction (hcce.neural.ordered): left to right, the same bits
in every batch shape. Oracle: a float32 NumPy loop adding the terms one by one, at batch sizes
on both sides of where XLA:CPU switches to a library kernel for the matrix product (128 rows)
and for reductions (64 rows of the pattern measures)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from hcce.brain.measures import pattern_measure
from hcce.experiments.runner import resolve_experiment
from hcce.neural.network import motor_from_activity, readout_weights
from hcce.neural.ordered import ordered_matvec, ordered_sum


def _left_to_right(x: np.ndarray) -> np.ndarray:
    total = x[..., 0].astype(np.float32)
    for i in range(1, x.shape[-1]):
        total = (total + x[..., i]).astype(np.float32)
    return total


@pytest.mark.parametrize("rows", [8, 512])
def test_ordered_sum_and_matvec_add_left_to_right(rows: int) -> None:
    rng = np.random.default_rng(rows)
    x = (rng.standard_normal((rows, 37)) * 10.0 ** rng.integers(-3, 3, 37)).astype(np.float32)
    w = rng.standard_normal((3, 37)).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(jax.jit(ordered_sum)(x)), _left_to_right(x))
    got = np.asarray(jax.jit(lambda v: ordered_matvec(v, w))(x))
    np.testing.assert_array_equal(got, _left_to_right((x[:, None, :] * w).astype(np.float32)))


def test_motor_read_out_and_pattern_measure_do_not_depend_on_the_batch_size() -> None:
    spec = resolve_experiment("redesign-pm-t12").model
    rng = np.random.default_rng(0)
    weights = readout_weights(spec)
    a = rng.random((512, weights.shape[-1]), dtype=np.float32)
    motor = jax.jit(lambda x: motor_from_activity(spec, x))
    whole = np.asarray(motor(a))
    parts = np.concatenate([np.asarray(motor(a[i : i + 16])) for i in range(0, 512, 16)])
    np.testing.assert_array_equal(whole, parts)
    want = spec.config.v_max * a @ (weights[:, 0] - weights[:, 1]).T
    np.testing.assert_allclose(whole, want, rtol=1e-5, atol=1e-7)

    sums = rng.random((256, 2, 36), dtype=np.float32) * 50
    counts = rng.integers(1, 60, (256, 2)).astype(np.int32)
    measure = jax.jit(pattern_measure)
    whole = np.asarray(measure(sums, counts))
    eights = [np.asarray(measure(sums[i : i + 8], counts[i : i + 8])) for i in range(0, 256, 8)]
    np.testing.assert_array_equal(whole, np.concatenate(eights))
