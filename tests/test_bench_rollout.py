"""``hcce bench --quick --json``: one JSON object with the documented keys (shape only; the
numbers are measured, never asserted: CI machines are noisy)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from experiment_cases import STAGE_1, write
from hcce.cli import app
from hcce.experiments.runner import resolve_experiment, run_experiment
from hcce.neural.native import available
from hcce.neural.native.build import gather_mode, vector_width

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
    assert out["step_shares"] is None  # not measured in a quick run (each share compiles)
    # the shipped stage 2 by hand: its lifetimes x steps per evaluation, at the stated count
    assert out["shipped_stage2_experiment"] == "redesign-pm-t12"
    exp = resolve_experiment("redesign-pm-t12")
    steps = len(exp.tasks) * exp.evaluation.lifetimes * exp.world.lifetime_steps
    per_epoch = out["shipped_stage2_evaluations_per_epoch"] * steps
    assert out["shipped_stage2_assembly_steps_per_epoch"] == per_epoch
    minutes = per_epoch / out["assembly_steps_per_s"] * 70 / 60
    assert out["projected_run_minutes_shipped_stage2"] == pytest.approx(minutes, rel=1e-12)
    # the headline is the XLA env step (the default); the native env step has its own rows
    fastest = [r for r in out["rows"] if r["path"] == out["path"]]
    xla_env = [r["steps_per_s"] for r in fastest if r["env"] == "xla"]
    assert out["assembly_steps_per_s"] == max(xla_env)
    native_env = [r["steps_per_s"] for r in fastest if r["env"] == "native"]
    # the shipped stage 2 names the native env step: it runs it where the kernel is the brain
    assert out["shipped_stage2_env"] == ("native" if out["path"] == "native" else "xla")
    if out["path"] != "native":
        assert not native_env and out["native_env_ratio"] is None
        assert out["kernel_gather"] is None
        return
    assert out["kernel_gather"] == gather_mode()
    assert out["assembly_steps_per_s_native_env"] == max(native_env)
    rate = out["assembly_steps_per_s_native_env"]
    assert out["native_env_ratio"] == pytest.approx(rate / out["assembly_steps_per_s"])
    minutes = per_epoch / rate * 70 / 60
    assert out["projected_run_minutes_shipped_stage2_native_env"] == pytest.approx(minutes)


def test_bench_epoch_of_a_run(tmp_path) -> None:
    # A run's next epoch, group path on and off: the same measures bit for bit (the bench
    # hashes every chunk's), and the documented keys.
    if not available()[0]:
        pytest.skip(f"native kernel unavailable: {available()[1]}")
    run_dir = tmp_path / "s1"
    # Chunks of 64: the epoch's at most ~30 distinct networks and the last one's padding
    # copies, so the chunk timed holds full groups of identical lanes whatever it shares.
    text = STAGE_1.replace("epochs = 2", "epochs = 1").replace("chunk_size = 8", "chunk_size = 64")
    run_experiment(write(tmp_path, "s1", text), run_dir)
    result = CliRunner().invoke(app, ["bench", "epoch", "--run", str(run_dir), "--quick", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output.strip().splitlines()[-1])
    assert out["identical"] is True
    assert out["epoch"] == 1 and out["parts_timed"] == 1
    assert out["chunk_size"] == out["part_size"] == 64  # quick: one chunk
    assert 0.0 <= out["group_share"] <= 1.0
    if vector_width() <= 8:
        assert out["group_share"] > 0.0
    assert out["assembly_steps_per_s"] > 0 and out["assembly_steps_per_s_tiles_only"] > 0
    # the native env step: its own last bits, the same measures to float32 rounding here
    assert out["assembly_steps_per_s_native_env"] > 0
    assert 0.0 <= out["native_env_max_pattern_diff"] < 1e-3


def test_bench_epoch_needs_a_run(tmp_path) -> None:
    for args in (["bench", "epoch"], ["bench", "rollout", "--run", str(tmp_path)]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code != 0 and "--run RUN_DIR" in result.output
        assert "Traceback" not in result.output
    result = CliRunner().invoke(app, ["bench", "epoch", "--run", str(tmp_path / "none")])
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output


def test_step_shares_sum_to_the_step(monkeypatch) -> None:
    """The shares arithmetic on stand-in timings: a part's share is what the step loses
    without it, the rest what remains (the ablations themselves: test_brain_rollout)."""
    from hcce.bench import rollout

    seconds = {(): 10.0, ("brain",): 4.0, ("world",): 9.0, ("measures",): 10.5}
    monkeypatch.setattr(rollout, "best_time", lambda run, repeats, warmup: run())

    import hcce.brain.rollout as br

    monkeypatch.setattr(br, "run_lifetimes", lambda p, k, s, l, config, r: seconds[config.ablate])
    shares = rollout.step_shares("jax", 8, quick=True)
    assert shares["kernel"] == pytest.approx(0.6) and shares["world"] == pytest.approx(0.1)
    assert shares["measures"] == 0.0  # a part that seems to cost less than nothing: 0
    assert shares["rest"] == pytest.approx(0.3)
    steps = 8 * rollout.random_batch(8, True)[0].world.lifetime_steps
    assert shares["step_us"] == pytest.approx(10.0 / steps * 1e6)
