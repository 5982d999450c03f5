"""Small timing helpers shared by the benchmarks: best-of-n wall time of a blocking call."""

from __future__ import annotations

import time
from collections.abc import Callable

import jax


def best_time(fn: Callable[[], object], repeats: int = 3, warmup: bool = False) -> float:
    """Seconds of the fastest of ``repeats`` calls of ``fn`` (results blocked on); with
    ``warmup`` one untimed call first (compilation)."""
    if warmup:
        jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def rate_for(fn: Callable[[], object], min_seconds: float) -> float:
    """Calls per second of a (slow, Python) ``fn``, run for at least ``min_seconds``."""
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return calls / elapsed
