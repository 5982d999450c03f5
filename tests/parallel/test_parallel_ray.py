"""The ray backend on a real local Ray cluster (2 CPUs): the same populations, fitness and
champion as the local backend, for 1 and 2 workers, also when an actor dies mid-epoch."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install hcce[ray])")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
from experiment_cases import STAGE_1, write  # noqa: E402
from hcce import coevo, parallel, store  # noqa: E402
from hcce.experiments.evaluator import backend_evaluator  # noqa: E402
from hcce.experiments.loop import evolve  # noqa: E402
from hcce.experiments.runner import prepare, resolve_experiment, run_experiment  # noqa: E402

# ray.init forks its daemons from this process, where JAX is imported: JAX warns at the fork
# (the children exec at once); the backend silences the same warning around ray.init.
pytestmark = pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    return write(tmp_path_factory.mktemp("files"), "s1", STAGE_1)


@pytest.fixture(scope="module")
def local_run(experiment, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "local"
    run_experiment(experiment, out, brain="jax")
    return out


def outcome(run_dir: Path) -> dict[str, np.ndarray]:
    """Final populations and fitness (checkpoint arrays) and the champion's genomes."""
    arrays = dict(store.RunDir.open(run_dir).load_latest().arrays)
    genomes = store.load_champion(run_dir).genomes
    return arrays | {f"champion/{k}": np.asarray(v) for k, v in genomes.items()}


def assert_identical(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize("workers", [2, 1])
def test_ray_matches_local(cluster, experiment, local_run, tmp_path, workers) -> None:
    out = tmp_path / f"ray{workers}"
    run_experiment(experiment, out, brain="jax", evaluation="ray", workers=workers)
    assert_identical(outcome(out), outcome(local_run))
    record = store.RunDir.open(out).info["backend"]
    assert record["evaluation"] == "ray"
    assert record["workers"] == workers
    assert record["brain"] == "jax"
    # the chunk shape the workers' devices chose (a CPU: the experiment's)
    assert record["chunk_size"] == resolve_experiment(experiment).evaluation.chunk_size
    assert store.RunDir.open(local_run).info["backend"]["evaluation"] == "local"


class StallOnFirstWait:
    """The first wait for results comes back empty, as if every chunk were late."""

    def __init__(self) -> None:
        self.stalled = False

    def __getattr__(self, name):
        return getattr(ray, name)

    def wait(self, refs, **kwargs):
        if not self.stalled:
            self.stalled = True
            return [], list(refs)
        return ray.wait(refs, **kwargs)


class KillOnFirstWait:
    """Stands in for the ``ray`` module inside the backend: kills one actor the first time
    the backend waits for results, i.e. with that actor's chunks in flight."""

    def __init__(self, backend) -> None:
        self.backend, self.killed = backend, False

    def __getattr__(self, name):
        return getattr(ray, name)

    def wait(self, *args, **kwargs):
        if not self.killed:
            self.killed = True
            ray.kill(self.backend.actors()[0])
        return ray.wait(*args, **kwargs)


def test_killed_actor_and_straggler_epochs_complete(cluster, experiment) -> None:
    """Epoch 1: an actor is killed mid-epoch; epoch 2: every chunk looks late and is sent
    to a second actor. Both complete, with the local backend's numbers."""
    exp = resolve_experiment(experiment)
    setup = prepare(exp, {}, "jax")
    local = coevo.init(setup.engine, seed=3)
    local, _ = evolve(setup.engine, setup.evaluator, 3, state=local)
    with parallel.make_backend("ray", exp, "jax", factory=backend_evaluator, workers=2) as backend:
        state = coevo.init(setup.engine, seed=3)
        state, _ = coevo.epoch(setup.engine, state, backend)  # warm: both actors compiled
        backend._ray = KillOnFirstWait(backend)
        state, _ = coevo.epoch(setup.engine, state, backend)
        assert backend._ray.killed
        assert backend.replaced >= 1
        backend.straggler_min_s, backend.straggler_factor = 0.0, 0.0  # every chunk is late
        backend._ray = StallOnFirstWait()
        state, _ = coevo.epoch(setup.engine, state, backend)
        assert backend.resubmitted >= 1
        backend._ray = ray
        champion = coevo.select_champion(setup.engine, state, backend)
    for name in setup.engine.names:
        np.testing.assert_array_equal(state.populations[name], local.populations[name])
        np.testing.assert_array_equal(state.fitness[name], local.fitness[name])
    expected = coevo.select_champion(setup.engine, local, setup.evaluator)
    assert champion.ids == expected.ids
    assert champion.score == expected.score


def test_version_mismatch_is_one_line(cluster, experiment, monkeypatch) -> None:
    import hcce

    monkeypatch.setattr(hcce, "__version__", "0.0.0-other")
    with pytest.raises(parallel.BackendError, match=r"runs hcce .* this driver hcce 0\.0\.0-other"):
        exp = resolve_experiment(experiment)
        parallel.make_backend("ray", exp, "jax", factory=backend_evaluator, workers=1)


def test_too_many_workers(cluster, experiment) -> None:
    with pytest.raises(parallel.BackendError, match="need 6 CPUs"):
        exp = resolve_experiment(experiment)
        parallel.make_backend(
            "ray", exp, "jax", factory=backend_evaluator, workers=3, cpus_per_worker=2
        )


def test_bench_quick_runs_on_the_cluster(cluster) -> None:
    from rich.console import Console

    from hcce.bench import parallel as bench

    console = Console(record=True, width=120)
    result = bench.run(quick=True, console=console)
    assert set(result["seconds"]) >= {"local", "ray, 1 worker", "ray, 2 workers"}
    assert all(result["identical"].values())
    assert "overhead" in console.export_text()


def test_workers_that_never_start_time_out_naming_one(
    cluster, experiment, tmp_path, monkeypatch
) -> None:
    """A worker Ray cannot place (it asks for a GPU the cluster lacks) sits in start-up: the
    backend reports progress, then gives up after the settable timeout with one line naming
    the worker and what it was waiting for, before any file of the run is written."""
    heard = []
    exp = resolve_experiment(experiment)
    with pytest.raises(parallel.BackendError) as err:
        parallel.make_backend("ray", exp, "jax", factory=backend_evaluator, workers=1,
                              gpus_per_worker=1.0, start_timeout_s=1.5,
                              on_start=heard.append)  # fmt: skip
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("Ray worker 1 of 1 did not start within 1.5 s: its process never")
    assert "HCCE_RAY_START_TIMEOUT" in message
    # the run it was for stays as it was: here, never started
    monkeypatch.setenv("HCCE_RAY_START_TIMEOUT", "1")
    out = tmp_path / "never"
    with pytest.raises(parallel.BackendError, match="within 1 s"):
        run_experiment(experiment, out, brain="jax", evaluation="ray", workers=1,
                       gpus_per_worker=1.0, notify=heard.append)  # fmt: skip
    assert not out.exists()


def test_start_timeout_from_the_environment(monkeypatch) -> None:
    from hcce.parallel.ray_backend import start_timeout

    monkeypatch.setenv("HCCE_RAY_START_TIMEOUT", "12.5")
    assert start_timeout() == 12.5 and start_timeout(3) == 3.0
    monkeypatch.setenv("HCCE_RAY_START_TIMEOUT", "soon")
    with pytest.raises(parallel.BackendError, match="HCCE_RAY_START_TIMEOUT='soon': expected"):
        start_timeout()
    monkeypatch.delenv("HCCE_RAY_START_TIMEOUT")
    assert start_timeout() == 300.0


def test_a_study_on_ray_equals_the_study_run_here(cluster, tmp_path) -> None:
    """A seed as a Ray task: the same stage results and final populations as running it in
    this process (the worker has this process's host devices and threads, so it also reuses
    its compiled code)."""
    from experiment_cases import stage_texts, tiny_study
    from hcce.experiments import study as st

    s1, _ = stage_texts("r", trials=1, pattern_measures=True)
    text = tiny_study("tiny-ray", [1], "r1", write(tmp_path, "r1", s1), epochs=2)
    study = st.study_from_text(text, str(write(tmp_path, "tiny-ray-study", text)))
    here = st.run_study(study, tmp_path / "here", say=lambda _: None)
    heard: list[str] = []
    there = st.run_study(study, tmp_path / "ray", say=heard.append, backend="ray",
                         cpus_per_seed=2)  # fmt: skip
    assert any("1 seeds on Ray, 2 CPUs each" in line for line in heard)
    drop = {"study_seconds", "wall_seconds", "build", "command"}
    assert [{k: v for k, v in r.items() if k not in drop} for r in here] == [
        {k: v for k, v in r.items() if k not in drop} for r in there
    ]
    for seed in (1,):
        a = store.RunDir.open(tmp_path / "here" / f"seed-{seed}" / "r1").load_latest()
        b = store.RunDir.open(tmp_path / "ray" / f"seed-{seed}" / "r1").load_latest()
        for name, array in a.arrays.items():
            assert np.array_equal(array, b.arrays[name], equal_nan=True), (seed, name)


def test_joining_ray_leaves_the_callers_sigterm_handler(monkeypatch) -> None:
    # ray.init sets the driver's SIGTERM handler to sys.exit (Ray's documented behaviour,
    # mimicked here); connect puts the caller's back, so the CLI's SIGTERM-as-Ctrl-C stands.
    import signal

    from hcce.parallel.ray_backend import connect

    def ray_init(**_kwargs):
        signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(signum))

    def mine(signum, frame):
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, mine)
    try:
        monkeypatch.setattr(ray, "is_initialized", lambda: False)
        monkeypatch.setattr(ray, "init", ray_init)
        assert connect(None, 1) is True
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, before)
