"""The fault campaign as tests: a real process killed at each window of a run (hit exactly,
by ``HCCE_FAULT``, not by timing), then resumed, ends bit for bit like a run never killed;
every damaged or edited file is refused with one line naming the file and the field, or
rebuilt losing nothing; commands that write refuse a place they cannot write first."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import store_kill_child as child
from typer.testing import CliRunner

from hcce import store
from hcce.cli import app
from hcce.experiments.loop import evolve
from hcce.store import KeepPolicy, RunDir, StoreError

CHILD = Path(child.__file__).resolve()
SRC = Path(store.__file__).resolve().parents[2]
EPOCHS = 8
cli = CliRunner()


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    """The run as it goes when nothing happens to it."""
    out = tmp_path_factory.mktemp("straight") / "run"
    child.run_toy(out, EPOCHS)
    return out


def _killed_at(point: str, run_dir: Path) -> None:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(SRC), "HCCE_FAULT": point}
    proc = subprocess.run(
        [sys.executable, str(CHILD), str(run_dir), str(EPOCHS)],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, (point, proc.stdout, proc.stderr)


def _checkpoints(run_dir: Path) -> list[int]:
    with RunDir.open(run_dir) as run:
        return run.checkpoints.epochs()


# point -> what the directory must show right after the kill
WINDOWS = {
    "run-json": lambda d: not (d / "run.json").exists() and (d / "config.toml").is_file(),
    "compile": lambda d: _checkpoints(d) == [],
    "metrics@4": lambda d: (
        _checkpoints(d) == [1, 2, 3] and len(RunDir.open(d).metrics().rows("epochs")) == 4
    ),  # epoch 4's rows outlived it
    "npz-temp@3": lambda d: (
        _checkpoints(d) == [1, 2] and any(".tmp." in p.name for p in (d / "checkpoints").iterdir())
    ),
    "npz-record@5": lambda d: (
        _checkpoints(d) == [1, 2, 3, 4] and (d / "checkpoints" / "epoch_000005.npz").is_file()
    ),
    "champion": lambda d: (d / "champion.npz").is_file() and not (d / "champion.json").exists(),
    "finish": lambda d: (
        (d / "summary.json").is_file()
        and json.loads((d / "run.json").read_text())["status"] == "running"
    ),
}


@pytest.mark.parametrize("point", list(WINDOWS))
def test_killed_at_each_window_resumes_bit_identical(tmp_path, straight, point) -> None:
    run_dir = tmp_path / "run"
    _killed_at(point, run_dir)
    assert WINDOWS[point](run_dir), f"the kill at {point} did not leave its window"
    if point == "run-json":
        with pytest.raises(StoreError, match="the run never started"):
            RunDir.resume(run_dir)
    child.run_toy(run_dir, EPOCHS)  # the resume: the same call as the first start
    child.assert_identical(run_dir, straight, EPOCHS)


def test_the_campaign_runs_on_a_rising_fitness(straight) -> None:
    """Selection ran on fitness, not only on secondary scores: best scores are non-zero and
    rise, so the bit-identity above covers ranking by fitness too."""
    with RunDir.open(straight) as run:
        best = run.metrics().epochs()["best_score"]
    assert best[0] > 0 and best[-1] > best[0]


# ---- metrics.sqlite lost -------------------------------------------------------------------


def _partial(tmp_path: Path, epochs: int = 6, keep: KeepPolicy | None = None) -> Path:
    engine, evaluate = child.engine_and_evaluator()
    run_dir = tmp_path / "run"
    with RunDir.create(run_dir, child.CONFIG, "kill-toy", seed=child.SEED, keep=keep) as run:
        evolve(engine, evaluate, epochs, run=run)
    return run_dir


@pytest.mark.parametrize("damage", ["deleted", "emptied", "rows dropped"])
def test_lost_metrics_are_rebuilt_from_the_checkpoints(tmp_path, straight, damage) -> None:
    run_dir = _partial(tmp_path)
    db = run_dir / "metrics.sqlite"
    if damage == "deleted":
        db.unlink()
    elif damage == "emptied":
        db.write_bytes(b"")
    else:
        with sqlite3.connect(db) as conn:
            for table in ("epochs", "species", "measures"):
                conn.execute(f"DELETE FROM {table} WHERE epoch IN (1, 2)")
    child.run_toy(run_dir, EPOCHS)
    child.assert_identical(run_dir, straight, EPOCHS)  # the metrics rows included


def test_lost_metrics_whose_checkpoints_are_pruned_are_refused(tmp_path) -> None:
    run_dir = _partial(tmp_path, keep=KeepPolicy(last=2))
    (run_dir / "metrics.sqlite").unlink()
    before = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    with pytest.raises(StoreError) as err:
        child.run_toy(run_dir, EPOCHS)
    message = str(err.value)
    assert message.startswith(f"{run_dir / 'metrics.sqlite'}: the metrics of epochs 0-3 of")
    assert "cannot be rebuilt" in message and "\n" not in message
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == before
    assert json.loads((run_dir / "run.json").read_text())["status"] == "running"


def test_a_metrics_file_that_is_not_a_database_is_named(tmp_path) -> None:
    run_dir = _partial(tmp_path, epochs=2)
    (run_dir / "metrics.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(StoreError, match=r"metrics.sqlite: cannot use metrics database"):
        child.run_toy(run_dir, EPOCHS)


# ---- config.toml edited --------------------------------------------------------------------


def test_an_edited_config_is_refused_and_epochs_alone_may_change(tmp_path) -> None:
    run_dir = _partial(tmp_path, epochs=2)
    config = run_dir / "config.toml"
    config.write_text(child.CONFIG.replace("epochs = 10", "epochs = 12"))  # the target only
    RunDir.resume(run_dir).close()
    config.write_text(child.CONFIG + "trials = 3\n")  # a setting: the run would change
    with pytest.raises(StoreError, match=r"config.toml: was changed since the run started"):
        RunDir.resume(run_dir)
    result = cli.invoke(app, ["resume", str(run_dir)])
    assert result.exit_code == 2 and "was changed since the run started" in result.output
    assert "Traceback" not in result.output


# ---- run.json of the wrong shape -----------------------------------------------------------

BAD_FIELDS = [
    ({"resumes": "oops"}, "field 'resumes' must be a list, got a string 'oops'"),
    ({"meta": [1, 2]}, "field 'meta' must be an object, got a list [1, 2]"),
    ({"seed": "abc"}, "field 'seed' must be an integer, got a string 'abc'"),
    ({"seed": "3"}, "field 'seed' must be an integer, got a string '3'"),
    ({"seed": -1}, "field 'seed' must be in [0, 2**63), got -1"),
    ({"status": "paused"}, "field 'status' must be one of running, interrupted, finished"),
    ({"resumes": [1]}, "field 'resumes' entry 0 must be an object, got an integer"),
    ({"meta": {"epochs": "ten"}}, "field 'meta.epochs' must be an integer >= 0"),
    ({"name": None}, "field 'name' must be a string, got null"),
]


@pytest.mark.parametrize(("change", "expected"), BAD_FIELDS, ids=[str(c) for c, _ in BAD_FIELDS])
def test_a_run_record_of_the_wrong_shape_is_named(tmp_path, change, expected) -> None:
    run_dir = _partial(tmp_path, epochs=1)
    path = run_dir / "run.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **change}))
    for open_it in (RunDir.open, RunDir.resume):
        with pytest.raises(StoreError) as err:
            open_it(run_dir)
        assert str(err.value).startswith(f"{path}: {expected}")
    result = cli.invoke(app, ["resume", str(run_dir)])
    assert result.exit_code == 2 and expected in result.output.replace("\n", " ")
    assert "Traceback" not in result.output


# ---- never started, busy -------------------------------------------------------------------


def test_resume_of_a_run_that_never_started_says_so(tmp_path) -> None:
    run_dir = tmp_path / "run"
    _killed_at("run-json", run_dir)
    result = cli.invoke(app, ["resume", str(run_dir)])
    assert result.exit_code == 2 and "the run never started" in result.output


def test_a_busy_run_names_the_process_holding_it(tmp_path) -> None:
    run_dir = _partial(tmp_path, epochs=1)
    with RunDir.resume(run_dir):  # this process writes it now
        holder = f"run is in use by process {os.getpid()}"
        for resume in (False, True):
            with pytest.raises(StoreError, match=holder):
                RunDir.create(run_dir, child.CONFIG, "kill-toy", seed=child.SEED, resume=resume)


# ---- places that cannot be written ---------------------------------------------------------


def _read_only_dir() -> Path | None:
    """A directory even root cannot create a file in (sysfs, usually)."""
    for candidate in (Path("/sys"), Path("/proc/sys")):
        try:
            (candidate / "hcce-probe").open("xb").close()
        except OSError:
            if candidate.is_dir():
                return candidate
        else:  # pragma: no cover - a writable /sys
            (candidate / "hcce-probe").unlink()
    return None


def test_report_into_a_read_only_place_is_one_line_before_any_work(tmp_path) -> None:
    read_only = _read_only_dir()
    if read_only is None:
        pytest.skip("no read-only mount on this machine")
    run_dir = _partial(tmp_path, epochs=1)
    result = cli.invoke(app, ["report", str(run_dir), "--out", str(read_only / "r.html")])
    assert result.exit_code == 2, result.output
    assert f"--out {read_only / 'r.html'}: {read_only}: is not writable" in result.output
    assert "Traceback" not in result.output
    result = cli.invoke(app, ["report", str(run_dir), "--figures", str(read_only / "figs")])
    assert result.exit_code == 2 and "--figures" in result.output


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a chmod 555 directory")
def test_report_of_a_read_only_run_directory(tmp_path) -> None:
    run_dir = _partial(tmp_path, epochs=1)
    run_dir.chmod(0o555)
    try:
        result = cli.invoke(app, ["report", str(run_dir)])
    finally:
        run_dir.chmod(0o755)
    assert result.exit_code == 2 and "is not writable" in result.output


def test_check_writable_names_the_directory(tmp_path) -> None:
    from hcce.store.atomic import check_writable

    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match=r"file/sub: cannot create directory"):
        check_writable(tmp_path / "file" / "sub")
    check_writable(tmp_path / "new" / "deep")  # created
    assert (tmp_path / "new" / "deep").is_dir()
    assert list((tmp_path / "new" / "deep").iterdir()) == []  # the probe file is gone
