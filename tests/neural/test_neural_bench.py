"""The network benchmark runs at a tiny size and reports sane, side-by-side numbers."""

from __future__ import annotations

import io

from rich.console import Console

from hcce.bench.network import run


def test_network_benchmark_quick() -> None:
    out = io.StringIO()
    results = run(quick=True, console=Console(file=out, width=120))
    text = out.getvalue()
    assert "NumPy ref" in text and "fixed / plastic" in text and "2 devices / 1" in text
    assert {(r.batch, r.learn) for r in results} == {(1, False), (1, True), (4, False), (4, True)}
    assert {r.devices for r in results if r.batch == 4} == {1, 2}
    assert all(r.steps_per_s > 0 for r in results)
