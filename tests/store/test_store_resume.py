"""Resume after a real kill continues from the last complete epoch and ends identical, bit
for bit, to an uninterrupted run with the same seed (docs/model.md §8); a damaged checkpoint
is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import store_kill_child as child

from hcce import coevo, store
from hcce.experiments.loop import evolve
from hcce.store import RunDir, StoreError

CHILD = Path(child.__file__).resolve()
EPOCHS = 8
SRC = Path(coevo.__file__).resolve().parents[2]


ENV = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(SRC)}


def _child(run_dir: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(CHILD), str(run_dir), str(EPOCHS), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )


def _uninterrupted(tmp_path: Path) -> Path:
    out = tmp_path / "straight"
    child.run_toy(out, EPOCHS)
    return out


def _resume(run_dir: Path) -> None:
    child.run_toy(run_dir, EPOCHS)


def _assert_identical(a: Path, b: Path) -> None:
    child.assert_identical(a, b, EPOCHS)


def test_sigkill_mid_run_then_resume_is_bit_identical(tmp_path) -> None:
    run_dir = tmp_path / "killed"
    seen = []
    with _child(run_dir, "--slow", "0.15") as proc:
        try:
            for line in proc.stdout:  # type: ignore[union-attr]
                seen.append(line.strip())
                if line.strip() == "done 3":
                    proc.send_signal(signal.SIGKILL)  # meanwhile it goes on with epoch 4
                    break
            seen += proc.communicate(timeout=60)[0].splitlines()
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == -signal.SIGKILL, seen
    killed = RunDir.open(run_dir)
    assert killed.status == "running"
    assert 3 <= killed.latest_checkpoint() < EPOCHS
    _resume(run_dir)
    resumed = RunDir.open(run_dir)
    assert resumed.status == "finished" and len(resumed.info["resumes"]) == 1
    assert resumed.info["resumes"][0]["from_checkpoint"] >= 3
    _assert_identical(run_dir, _uninterrupted(tmp_path))


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_resume_refuses_a_damaged_latest_checkpoint(tmp_path, damage) -> None:
    engine, evaluate = child.engine_and_evaluator()
    run_dir = tmp_path / "r"
    with RunDir.create(run_dir, child.CONFIG, "kill-toy", seed=child.SEED) as run:
        evolve(engine, evaluate, 4, run=run)
    npz = run_dir / "checkpoints" / "epoch_000004.npz"
    data = npz.read_bytes()
    if damage == "truncate":
        npz.write_bytes(data[:100])
    else:
        npz.write_bytes(data[:500] + bytes([data[500] ^ 0x80]) + data[501:])
    with pytest.raises(StoreError, match=r"checkpoints/epoch_000004.npz: checksum mismatch"):
        _resume(run_dir)
    with RunDir.open(run_dir) as run:  # nothing was changed by the refused resume
        assert run.status == "running" and run.checkpoints.epochs() == [1, 2, 3, 4]
        assert npz.read_bytes() != data


def test_checkpoint_of_another_hierarchy_is_named(tmp_path) -> None:
    engine, evaluate = child.engine_and_evaluator()
    with RunDir.create(tmp_path / "r", child.CONFIG, "kill-toy", seed=child.SEED) as run:
        evolve(engine, evaluate, 2, run=run)
        other = coevo.make_engine(
            [coevo.cg("top", 12, ["A"], fitness={"task": "score"}), coevo.ps("A", 9, 3)]
        )
        with pytest.raises(
            StoreError, match=r"epoch_000002.npz: checkpoint species 'top': members"
        ):
            store.load_state(run, other)
