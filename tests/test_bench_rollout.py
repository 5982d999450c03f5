"""``hcce bench --quick --json``: one JSON object with the documented keys (shape only; the
numbers are measured, never asserted: CI machines are noisy)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from hcce.cli import app

KEYS = {
    "assembly_steps_per_s",
    "synapse_updates_per_s",
    "reference_ratio",
    "peak_fraction",
    "epoch_seconds",
    "projected_run_minutes",
    "compile_seconds",
    "peak_memory_mb",
}


def test_bench_quick_json() -> None:
    result = CliRunner().invoke(app, ["bench", "--quick", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output.strip().splitlines()[-1])
    assert set(out) >= KEYS
    assert all(isinstance(out[k], float) and out[k] > 0 for k in KEYS)
    assert {r["path"] for r in out["rows"]} >= {"jax"}
    # the paper's protocol is one lifetime per task; the shipped redesign evaluates more
    ratio = out["projected_run_minutes_shipped"] / out["projected_run_minutes"]
    assert abs(ratio - out["shipped_lifetimes"]) < 1e-9
