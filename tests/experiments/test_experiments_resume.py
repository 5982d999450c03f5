"""``hcce run`` killed for real mid-run, then ``hcce resume``: the same champion and final
populations as an uninterrupted run with the same seed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiment_cases import STAGE_1, STAGE_2, write
from hcce import store
from hcce.cli import app

HCCE = [sys.executable, "-m", "hcce.cli"]


def _env() -> dict:
    return {**os.environ, "JAX_PLATFORMS": "cpu"}


@pytest.fixture(scope="module")
def four_epochs(tmp_path_factory) -> tuple[Path, Path]:
    """The experiment (4 epochs) and its run, uninterrupted."""
    tmp = tmp_path_factory.mktemp("clean")
    path = write(tmp, "s1", STAGE_1.replace("epochs = 2", "epochs = 4"))
    subprocess.run([*HCCE, "run", str(path), "--out", str(tmp / "clean")], check=True,
                   env=_env(), capture_output=True)  # fmt: skip
    return path, tmp / "clean"


# A kill while the first epoch compiles, and one between epoch 3's .npz and its record
# (hcce.faults: the process kills itself there, so the window is hit every time).
@pytest.mark.parametrize("point", ["compile", "npz-record@3"])
def test_kill_and_resume_equals_uninterrupted(tmp_path: Path, four_epochs, point) -> None:
    path, clean = four_epochs
    killed = tmp_path / "killed"
    proc = subprocess.run([*HCCE, "run", str(path), "--out", str(killed)],
                          env={**_env(), "HCCE_FAULT": point}, capture_output=True)  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    with store.RunDir.open(killed) as run:
        assert run.status == "running"
        assert run.checkpoints.epochs() == ([] if point == "compile" else [1, 2])
    resumed = subprocess.run([*HCCE, "resume", str(killed)], env=_env(), capture_output=True,
                             text=True)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    a = store.RunDir.open(clean).load_latest()
    b = store.RunDir.open(killed).load_latest()
    assert a.epoch == b.epoch == 4
    for name, array in a.arrays.items():
        assert np.array_equal(array, b.arrays[name], equal_nan=True), name
    ma, mb = store.RunDir.open(clean).metrics(), store.RunDir.open(killed).metrics()
    assert ma.rows("species") == mb.rows("species") and ma.rows("measures") == mb.rows("measures")
    ca, cb = store.load_champion(clean), store.load_champion(killed)
    for name, genome in ca.genomes.items():
        assert np.array_equal(genome, cb.genomes[name])
    again = CliRunner().invoke(app, ["resume", str(killed)])
    assert again.exit_code == 2 and "finished" in again.output


def test_sigterm_stops_a_run_as_ctrl_c_does(tmp_path: Path, four_epochs) -> None:
    # A cluster scheduler's SIGTERM (SLURM's scancel or time limit, `kill PID`) once the first
    # epoch is written: the run keeps its complete epochs, is marked interrupted, says how to
    # go on (exit 130, as Ctrl-C), and resumes to the uninterrupted result.
    path, clean = four_epochs
    out = tmp_path / "termed"
    proc = subprocess.Popen([*HCCE, "run", str(path), "--out", str(out)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 300
    while not list(out.glob("checkpoints/*.json")) and proc.poll() is None:
        assert time.monotonic() < deadline, "no epoch written in 300 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=300)
    line = " ".join(stderr.split())
    with store.RunDir.open(out) as run:
        done = run.checkpoints.epochs()
        assert proc.returncode == 130, stderr
        assert run.status == "interrupted" and 1 <= len(done) < 4, (run.status, done)
    assert f"keeps its {len(done)} complete epochs; go on with: hcce resume {out}" in line
    assert "Traceback" not in stderr
    resumed = subprocess.run([*HCCE, "resume", str(out)], env=_env(), capture_output=True,
                             text=True)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    a, b = store.RunDir.open(clean).load_latest(), store.RunDir.open(out).load_latest()
    assert a.epoch == b.epoch == 4
    for name, array in a.arrays.items():
        assert np.array_equal(array, b.arrays[name], equal_nan=True), name


def test_metrics_replaced_mid_run_stop_it_and_resume_rebuilds_them(tmp_path, four_epochs) -> None:
    # A `git stash` in the repository puts an older metrics.sqlite under a running run: the
    # run stops at its next epoch naming the file, and resuming it rebuilds the rows from the
    # checkpoints, equal to the uninterrupted run's.
    from hcce.experiments.runner import run_experiment
    from hcce.store import StoreError

    path, clean = four_epochs
    out = tmp_path / "stashed"
    older = tmp_path / "older.sqlite"

    def after(state, _log) -> None:
        db = out / "metrics.sqlite"
        if state.epoch == 1:
            older.write_bytes(db.read_bytes())
        if state.epoch == 2:
            older.replace(db)  # what a stash and its pop leave: a new file, epoch 1's rows

    with pytest.raises(StoreError, match=r"metrics\.sqlite: was replaced or removed"):
        run_experiment(path, out, on_epoch=after)
    with store.RunDir.open(out) as run:
        assert run.checkpoints.epochs() == [1, 2] and run.status == "running"
    result = CliRunner().invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    ma, mb = store.RunDir.open(clean).metrics(), store.RunDir.open(out).metrics()
    for table in ("species", "measures"):
        assert ma.rows(table) == mb.rows(table), table


def test_sigterm_raises_keyboard_interrupt_inside_a_command_only() -> None:
    from hcce.cli import sigterm_stops_like_ctrl_c

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), sigterm_stops_like_ctrl_c():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler runs at the next bytecode: never reached
    assert signal.getsignal(signal.SIGTERM) is before


def test_frozen_species_missing_from_the_source(tmp_path: Path) -> None:
    from hcce.experiments.runner import run_experiment

    s1 = STAGE_1.replace('"distance->A", "light->A", "A->SC"]', '"distance->A", "A->SC"]')
    s1 = s1.replace('["A", "distance->A", "light->A"]', '["A", "distance->A"]')
    run_experiment(write(tmp_path, "s1", s1.replace("epochs = 2", "epochs = 1")),
                   tmp_path / "runs" / "s1")  # fmt: skip
    message = "frozen species 'light->A' is missing from run 's1'"
    with pytest.raises(ValueError, match=message):
        run_experiment(write(tmp_path, "s2", STAGE_2), tmp_path / "runs" / "s2")


def test_resume_reads_source_runs_where_the_run_did(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hcce.cli import app
    from hcce.experiments.runner import run_experiment

    first = tmp_path / "elsewhere" / "first"  # not the sibling the default would look for
    run_experiment(write(tmp_path, "s1", STAGE_1.replace("epochs = 2", "epochs = 1")), first)
    out = tmp_path / "runs" / "s2"

    def stop(*_args, **_kwargs):
        raise KeyboardInterrupt  # as if killed after the first epoch

    with pytest.raises(KeyboardInterrupt):
        run_experiment(write(tmp_path, "s2", STAGE_2), out, sources={"s1": first}, on_epoch=stop)
    assert store.RunDir.open(out).status != "finished"
    result = CliRunner().invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    assert store.RunDir.open(out).status == "finished"


def test_resume_with_more_epochs_equals_a_longer_run(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hcce.cli import app
    from hcce.experiments.runner import run_experiment

    path = write(tmp_path, "s1", STAGE_1)  # its own target: 2 epochs
    clean, short = tmp_path / "clean", tmp_path / "short"
    run_experiment(path, clean, epochs=3)
    calls = []

    def stop_after_two(*_args, **_kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # killed with 2 epochs complete, before the champion

    with pytest.raises(KeyboardInterrupt):
        run_experiment(path, short, on_epoch=stop_after_two)
    fewer = CliRunner().invoke(app, ["resume", str(short), "--epochs", "1"])
    assert fewer.exit_code == 2 and "2 epochs are complete already" in fewer.output
    untouched = store.RunDir.open(short)
    assert untouched.status != "finished" and not untouched.info.get("resumes")  # nothing written
    result = CliRunner().invoke(app, ["resume", str(short), "--epochs", "3"])
    assert result.exit_code == 0, result.output
    run = store.RunDir.open(short)
    assert run.status == "finished" and run.info["meta"]["epochs"] == 3
    a, b = store.RunDir.open(clean).load_latest(), run.load_latest()
    assert a.epoch == b.epoch == 3
    for name, array in a.arrays.items():
        assert np.array_equal(array, b.arrays[name], equal_nan=True), name


def test_a_finished_run_goes_on_in_a_copy(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hcce.cli import app
    from hcce.experiments.runner import run_experiment

    path = write(tmp_path, "s1", STAGE_1)  # its own target: 2 epochs
    longer, done = tmp_path / "longer", tmp_path / "done"
    run_experiment(path, longer, epochs=3)
    run_experiment(path, done)
    champion = (done / "champion.npz").read_bytes()
    refused = CliRunner().invoke(app, ["resume", str(done)])
    assert refused.exit_code == 2 and "--out NEW --epochs N" in refused.output
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("mine")
    busy = CliRunner().invoke(app, ["resume", str(done), "--out", str(tmp_path / "full")])
    assert busy.exit_code == 2 and "not empty" in busy.output
    assert (tmp_path / "full" / "x").read_text() == "mine"
    cont = tmp_path / "cont"
    result = CliRunner().invoke(app, ["resume", str(done), "--out", str(cont), "--epochs", "3"])
    assert result.exit_code == 0, result.output
    original = store.RunDir.open(done)  # left as it was
    assert original.status == "finished" and original.latest_checkpoint() == 2
    assert (done / "champion.npz").read_bytes() == champion
    copy = store.RunDir.open(cont)
    assert copy.status == "finished" and copy.info["forked_from"]["epoch"] == 2
    assert copy.info["meta"]["epochs"] == 3
    a, b = store.RunDir.open(longer).load_latest(), copy.load_latest()
    assert a.epoch == b.epoch == 3
    for name, array in a.arrays.items():
        assert np.array_equal(array, b.arrays[name], equal_nan=True), name
    assert len(copy.metrics().epochs()["epoch"]) == 3  # the copied epochs and the new one


def test_a_champion_alone_is_a_source(tmp_path: Path, monkeypatch) -> None:
    # Stage 2 from stage 1's champion file (as from a shipped one): frozen species are the
    # champion's individuals, a seeded one starts as copies of it; resume finds it again.
    from typer.testing import CliRunner

    from hcce.cli import app
    from hcce.experiments.build import build_species
    from hcce.experiments.runner import load_source, resolve_experiment, run_experiment

    first = tmp_path / "first"
    run_experiment(write(tmp_path, "s1", STAGE_1.replace("epochs = 2", "epochs = 1")), first)
    champion = store.load_champion(first)
    source = load_source("s1", first / "champion.npz")
    stage_2 = write(tmp_path, "s2", STAGE_2)
    specs = {s.name: s for s in build_species(resolve_experiment(stage_2), {"s1": source})}
    for frozen in ("A", "distance->A", "light->A"):  # under G, frozen "one" from s1
        assert specs[frozen].size == 1
        assert np.array_equal(specs[frozen].seed_population[0], champion.genomes[frozen])
    seeded = specs["SC"].seed_population  # seed = { run = "s1" }: copies of the champion's SC
    assert seeded.shape[0] == specs["SC"].size
    assert np.array_equal(seeded, np.broadcast_to(champion.genomes["SC"], seeded.shape))

    out = tmp_path / "runs" / "s2"

    def stop(*_args, **_kwargs):
        raise KeyboardInterrupt  # killed after the first epoch

    with pytest.raises(KeyboardInterrupt):
        run_experiment(stage_2, out, sources={"s1": first / "champion.npz"}, on_epoch=stop)
    recorded = store.RunDir.open(out).info["meta"]["source_dirs"]
    assert recorded == {"s1": str((first / "champion.npz").resolve())}
    monkeypatch.chdir(tmp_path / "runs")  # resume from elsewhere: the path is absolute
    result = CliRunner().invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    assert store.RunDir.open(out).status == "finished"


def test_a_shipped_champion_source_is_recorded_by_name(tmp_path: Path, monkeypatch) -> None:
    from hcce.experiments.runner import load_source, source_location

    monkeypatch.chdir(tmp_path)
    assert source_location("wm-ss") == "shipped:wm-ss"
    (tmp_path / "wm-ss").mkdir()  # a run directory of that name here is what is meant
    assert source_location("wm-ss") == str((tmp_path / "wm-ss").resolve())
    source = load_source("wm-ss", "shipped:wm-ss")
    champion = store.load_champion("shipped:wm-ss")  # not the directory of that name here
    assert source.members["CG2"] == ("PFC", "PPC->PFC", "PFC->M1")
    assert np.array_equal(source.populations["PFC"][0], champion.genomes["PFC"])
    assert not source.populations["CG2"].any()  # every member a population of one: ID 0
    with pytest.raises(ValueError, match="nope: no champion file, run directory or shipped"):
        store.load_champion("shipped:nope")
    with pytest.raises(ValueError, match=r"no run directory or champion file at .*nowhere"):
        load_source("wm-ss", tmp_path / "nowhere")
