"""Sums whose order is fixed by construction, whatever the batch's shape.

XLA:CPU chooses how to evaluate a reduction or a small matrix product (its own loop,
vectorised one way or another, or a library kernel) from the whole array's shape, so the same
assembly's numbers could differ in the last bits between a scan of 16 assemblies and one of
128 (measured, JAX 0.10: the motor read-out's product from 128 rows on, the pattern measures'
means from 64). A chain of elementwise adds is evaluated in the order written at every shape,
so results never depend on how a batch is cut into scans, devices or threads.
"""

from __future__ import annotations

import jax
import numpy as np


def ordered_sum(x: jax.Array) -> jax.Array:
    """Sum over the last axis, left to right: ``((x0 + x1) + x2) + ...``."""
    total = x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i]
    return total


def ordered_matvec(x: jax.Array, weights: np.ndarray) -> jax.Array:
    """``x @ weights.T`` for ``x [..., n]`` and constant ``weights [m, n]``, each output the
    left-to-right sum of its ``n`` products: ``[..., m]``."""
    w = np.asarray(weights, dtype=x.dtype)
    return ordered_sum(x[..., None, :] * w)
