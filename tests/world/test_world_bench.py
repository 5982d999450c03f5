"""The world benchmark runs at a tiny size and reports sensible rates."""

from __future__ import annotations

import io

from rich.console import Console

from hcce.bench.world import run


def test_world_benchmark_quick() -> None:
    buf = io.StringIO()
    rates = run(quick=True, console=Console(file=buf, width=120))
    assert set(rates) == {
        "B=1",
        "B=8",
        "B=8 own keys",
        "loop",
        "numpy reference",
        "closed loop",
        "world share",
    }
    assert all(rate > 0 for rate in rates.values())
    text = buf.getvalue()
    assert "robot-steps/s" in text and "loop" in text and "closed-loop step" in text
