"""Backend selection, bad input as one-line errors, and the engine's ``map`` hook."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
from experiment_cases import STAGE_1, write
from hcce import coevo, parallel
from hcce.cli import app
from hcce.experiments.evaluator import backend_evaluator
from hcce.experiments.loop import evolve
from hcce.experiments.runner import prepare, resolve_experiment


@pytest.fixture
def experiment(tmp_path) -> Path:
    return write(tmp_path, "s1", STAGE_1)


def test_local_backend_is_the_evaluator(experiment) -> None:
    exp = resolve_experiment(experiment)
    setup = prepare(exp, {}, "jax")
    with parallel.make_backend("local", exp, "jax", factory=backend_evaluator) as local:
        assert local.describe()["evaluation"] == "local"
        assert local.chunk_size == local.describe()["chunk_size"] == exp.evaluation.chunk_size
        a, _ = evolve(setup.engine, local, 1, state=coevo.init(setup.engine, 1))
    b, _ = evolve(setup.engine, setup.evaluator, 1, state=coevo.init(setup.engine, 1))
    for name in setup.engine.names:
        np.testing.assert_array_equal(a.fitness[name], b.fitness[name])


def test_engine_uses_map_when_present() -> None:
    """All chunks in one ``map`` call (padded to the chunk size), the same result."""

    def evaluate(batch, key):
        return {"t": {"score": batch["A"].sum(1)}}

    class Mapped:
        def __init__(self) -> None:
            self.calls: list[int] = []

        def __call__(self, batch, key):
            raise AssertionError("map should be used")

        def map(self, chunks, key):
            self.calls.append(len(chunks))
            assert all(len(c["A"]) == 4 for c in chunks)
            return [evaluate(c, key) for c in chunks]

    batch = {"A": np.random.default_rng(0).random((10, 3))}
    key = coevo.keys.evaluation_key(0, 0)
    mapped = Mapped()
    got = coevo.evaluate_batch(mapped, batch, key, chunk_size=4)
    want = coevo.evaluate_batch(evaluate, batch, key, chunk_size=4)
    assert mapped.calls == [3]
    np.testing.assert_array_equal(got["t"]["score"], want["t"]["score"])


def test_unknown_backend_and_ray_options_without_ray(experiment) -> None:
    exp = resolve_experiment(experiment)
    with pytest.raises(parallel.BackendError, match="unknown evaluation backend 'spark'"):
        parallel.make_backend("spark", exp, "jax", factory=backend_evaluator)
    with pytest.raises(parallel.BackendError, match="need the ray backend"):
        parallel.make_backend("local", exp, "jax", factory=backend_evaluator, workers=2)


def test_missing_extra_is_one_line(experiment, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(parallel.BackendError, match=r'pip install "hcce\[ray\]"'):
        exp = resolve_experiment(experiment)
        parallel.make_backend("ray", exp, "jax", factory=backend_evaluator)


def test_unreachable_address_is_one_line_before_any_work(experiment, tmp_path) -> None:
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install hcce[ray])")
    out = tmp_path / "run"
    result = CliRunner().invoke(
        app,
        ["run", str(experiment), "--out", str(out), "--backend", "ray", "--address", "127.0.0.1:1"],
    )
    assert result.exit_code == 2
    assert "cannot reach a Ray cluster at 127.0.0.1:1" in result.output
    assert not out.exists()


def test_workers_whose_devices_size_chunks_differently_are_refused() -> None:
    """One chunk shape is compiled on every worker: workers whose devices pick different
    chunk sizes (e.g. GPUs of two memory sizes) are refused before any work."""
    import jax

    import hcce
    from hcce.brain.build_class import build_class
    from hcce.parallel.ray_backend import RayBackend

    def info(pid: int, chunk: int) -> dict:
        return {"version": hcce.__version__, "error": None, "jax": jax.__version__,
                "brain": "jax", "build": build_class("jax"), "node": "n", "pid": pid,
                "chunk_size": chunk}  # fmt: skip

    assert len(RayBackend._checked(None, [info(1, 64), info(2, 64)])) == 2
    with pytest.raises(parallel.BackendError, match=r"chunks differently \(64, 128 assemblies\)"):
        RayBackend._checked(None, [info(1, 64), info(2, 128)])
