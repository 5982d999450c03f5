"""Toy evaluators with known answers, for tests, examples and benchmarks (not the robot).

:func:`separable_evaluator` is a decomposable problem: the optimum is a known target genome
per PS species, and an assembly's measures are

* ``score = 1 - sum_s mean_g (x_{s,g} - t_{s,g})^2`` (optimum 1), and
* ``part_<s> = 1 - mean_g (x_{s,g} - t_{s,g})^2`` per PS species ``s``,

each multiplied by ``1 + jitter * u`` where ``u`` is uniform in [0,1) drawn from the epoch's
key: the same for every assembly (common random numbers) and a test that the key reaches the
evaluator. Every row depends on its genomes and the key only, so chunking changes nothing.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import numpy as np


def separable_targets(dims: Mapping[str, int], seed: int = 0) -> dict[str, np.ndarray]:
    """A target genome per PS species, inside [0.2, 0.8] so no clipping helps."""
    rng = np.random.default_rng(seed)
    return {name: rng.uniform(0.2, 0.8, size=d) for name, d in dims.items()}


def separable_evaluator(targets: Mapping[str, np.ndarray], task: str = "task", jitter: float = 0.0):
    """``evaluate(batch, key)`` for the decomposable problem above."""
    targets = {n: np.asarray(t, dtype=np.float64) for n, t in targets.items()}

    def evaluate(batch: Mapping[str, np.ndarray], key: jax.Array) -> dict:
        scale = 1.0
        if jitter:
            scale = 1.0 + jitter * float(jax.random.uniform(key))
        parts = {n: np.mean((np.asarray(batch[n]) - t) ** 2, axis=1) for n, t in targets.items()}
        score = 1.0 - sum(parts.values())
        measures = {"score": score * scale}
        measures.update({f"part_{n}": (1.0 - p) * scale for n, p in parts.items()})
        return {task: measures}

    return evaluate


def trivial_evaluator(tasks: tuple[str, ...] = ("task",)):
    """The cheapest meaningful evaluator: ``score`` = mean of every PS genome's first gene."""

    def evaluate(batch: Mapping[str, np.ndarray], key: jax.Array) -> dict:
        first = np.mean([np.asarray(g)[:, 0] for g in batch.values()], axis=0)
        return {t: {"score": first} for t in tasks}

    return evaluate
