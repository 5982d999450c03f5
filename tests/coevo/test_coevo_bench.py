"""The engine's benchmarks at a tiny size, and the paper-scale bookkeeping budget."""

from __future__ import annotations

import pytest

from hcce.coevo import bench


def test_paper_scale_bookkeeping_benchmark_runs() -> None:
    """9 PS species of 200, three CGs of 300, a top CG of 400. The time itself is reported by
    ``hcce bench coevo``, not asserted: CI machines are noisy."""
    b = bench.bookkeeping(scale=1.0, epochs=2)
    assert b.evaluations > 400  # the top's assemblies plus coverage
    assert b.bookkeeping_s > 0


def test_hcce_curve_is_monotone_and_within_budget() -> None:
    curve = bench.hcce_curve(seed=0, budget=300, size=8)
    used = [u for u, _ in curve]
    best = [b for _, b in curve]
    assert used == sorted(used) and used[-1] >= 300 and used[-2] < 300
    assert best == sorted(best)
    assert bench._needed([(10, 0.5), (20, 0.9995)], 1e-3) == 20
    assert bench._needed([(10, 0.5)], 1e-3) is None


def test_deap_curve_runs() -> None:
    pytest.importorskip("deap")
    curve = bench.deap_curve(seed=0, budget=200, size=6)
    assert curve[-1][0] >= 200 and curve[-1][1] > curve[0][1] - 1e-12


def test_run_quick_prints(capsys: pytest.CaptureFixture[str]) -> None:
    bench.run(quick=True)
    out = capsys.readouterr().out
    assert "coevo bookkeeping per epoch" in out
