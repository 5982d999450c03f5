"""Run directories: provenance, refusal to overwrite, resume rules, locking, permissions."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from hcce.store import RunDir, StoreError

CONFIG = 'name = "toy"\n[evolution]\nepochs = 5\n'


def _create(path: Path, **kw) -> RunDir:
    kw.setdefault("seed", 7)
    return RunDir.create(path, CONFIG, "toy", **kw)


def test_create_writes_config_and_provenance(tmp_path) -> None:
    out = tmp_path / "deep" / "run"
    with _create(out, backend={"kernel": "jax", "devices": 2}, meta={"note": "x"}) as run:
        assert run.status == "running" and run.seed == 7 and run.name == "toy"
    assert (out / "config.toml").read_text() == CONFIG
    info = json.loads((out / "run.json").read_text())
    assert info["format"] == "hcce.run" and info["format_version"] == 2
    assert info["hcce_version"] == "0.1.0" and info["seed"] == 7 and info["status"] == "running"
    assert len(info["commit"]) == 40 or info["commit"] == "unknown"
    assert info["backend"] == {"kernel": "jax", "devices": 2} and info["meta"] == {"note": "x"}
    assert info["machine"]["cpu_count"] == os.cpu_count() and info["started"].endswith("+00:00")
    assert info["versions"]["numpy"] == np.__version__ and isinstance(info["command"], list)
    opened = RunDir.open(out)
    assert opened.config == {"name": "toy", "evolution": {"epochs": 5}}
    assert opened.config_text == CONFIG


def test_finished_run_is_never_overwritten(tmp_path) -> None:
    run = _create(tmp_path / "r")
    run.save_checkpoint(1, {"a": np.zeros(2)}, {})
    run.finish({"best": 0.5})
    assert not run.writable or run.status == "finished"
    before = {p.name: p.read_bytes() for p in (tmp_path / "r").rglob("*") if p.is_file()}
    for resume in (False, True):
        with pytest.raises(StoreError, match="holds a finished run; refusing to overwrite"):
            _create(tmp_path / "r", resume=resume)
    with pytest.raises(StoreError, match="finished run; there is nothing to resume"):
        RunDir.resume(tmp_path / "r")
    after = {p.name: p.read_bytes() for p in (tmp_path / "r").rglob("*") if p.is_file()}
    assert after == before
    done = RunDir.open(tmp_path / "r")
    assert done.status == "finished" and done.summary()["best"] == 0.5
    assert done.summary()["last_checkpoint"] == 1
    with pytest.raises(StoreError, match="read-only"):
        done.save_checkpoint(2, {"a": np.zeros(2)}, {})
    with pytest.raises(StoreError, match="finished"):
        run.save_checkpoint(2, {"a": np.zeros(2)}, {})


def test_unfinished_run_needs_resume_with_the_same_config(tmp_path) -> None:
    out = tmp_path / "r"
    _create(out).close()
    with pytest.raises(StoreError, match="unfinished run; resume it"):
        _create(out)
    with pytest.raises(StoreError, match="different config or seed"):
        _create(out, seed=8, resume=True)
    with pytest.raises(StoreError, match="different config or seed"):
        RunDir.create(out, CONFIG.replace("5", "6"), "toy", seed=7, resume=True)
    assert json.loads((out / "run.json").read_text())["resumes"] == []
    # the same tables and values written otherwise (a resolved text, comments) are the same
    same = "# resolved from toy.toml\n" + CONFIG.replace("epochs = 5", "epochs   =   5")
    RunDir.create(out, same, "toy", seed=7, resume=True).close()
    assert len(json.loads((out / "run.json").read_text())["resumes"]) == 1
    with _create(out, resume=True) as run:
        assert run.info["resumes"][0]["from_checkpoint"] is None
    # resume=True into an empty place simply starts
    with _create(tmp_path / "fresh", resume=True) as run:
        assert run.status == "running"


def test_a_running_run_is_locked(tmp_path) -> None:
    run = _create(tmp_path / "r")
    with pytest.raises(StoreError, match=f"in use by process {os.getpid()} "):
        RunDir.resume(tmp_path / "r")
    run.close()
    RunDir.resume(tmp_path / "r").close()


def test_refuses_foreign_or_broken_directories(tmp_path) -> None:
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "thesis.tex").write_text("x")
    with pytest.raises(StoreError, match="busy: directory is not empty and holds no hcce run"):
        _create(tmp_path / "busy")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(StoreError, match="afile: output path exists and is not a directory"):
        _create(tmp_path / "afile")
    with pytest.raises(StoreError, match="not an hcce run directory"):
        RunDir.open(tmp_path / "busy")
    with pytest.raises(StoreError, match="no such run directory"):
        RunDir.open(tmp_path / "nothing")
    with pytest.raises(StoreError, match=r"config.toml: malformed TOML: .*line 1"):
        RunDir.create(tmp_path / "bad", "name = \n", "toy", seed=1)
    with pytest.raises(StoreError, match="seed must be an integer"):
        _create(tmp_path / "bad", seed="7")
    with pytest.raises(StoreError, match="not plain JSON"):
        _create(tmp_path / "bad", meta={"f": float("inf")})
    assert not (tmp_path / "bad").exists()
    # a run.json that was damaged is named
    _create(tmp_path / "dmg").close()
    (tmp_path / "dmg" / "run.json").write_text("{")
    with pytest.raises(StoreError, match=r"dmg/run.json: corrupt run record"):
        RunDir.open(tmp_path / "dmg")


def test_leftovers_of_an_interrupted_create_do_not_block(tmp_path) -> None:
    out = tmp_path / "r"
    out.mkdir()
    (out / "config.toml").write_text("half")
    (out / ".run.json.tmp.1.ab").write_text("{")
    with _create(out) as run:
        assert run.config_text == CONFIG
    assert not (out / ".run.json.tmp.1.ab").exists()


# Root ignores file modes, and user nobody cannot reach this interpreter (under /root), so the
# child starts as root, imports everything, then drops to nobody before it writes.
_CHILD = """
import os, sys
from hcce.store import RunDir, StoreError, provenance
provenance.provenance(), provenance.machine()  # read once, while /root is still readable
os.setgid(65534)
os.setuid(65534)
try:
    RunDir.create(sys.argv[1], 'a = 1', 'toy', seed=1)
except StoreError as e:
    print(e)
    sys.exit(2)
"""


def test_unwritable_output_directory(tmp_path) -> None:
    """Mode 0o555 directory: one-line error naming it, nothing written."""
    if os.geteuid() != 0:
        base = tmp_path
        ro = base / "ro"
        ro.mkdir(mode=0o500)
        try:
            for target in (ro, ro / "sub"):
                with pytest.raises(StoreError, match=str(target)) as err:
                    RunDir.create(target, "a = 1", "toy", seed=1)
                assert "Permission denied" in str(err.value) and "\n" not in str(err.value)
        finally:
            ro.chmod(0o700)
        return
    base = Path(tempfile.mkdtemp(prefix="hcce-ro-", dir="/tmp"))
    try:
        base.chmod(0o755)
        ro = base / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        for target, what in ((ro, "not writable"), (ro / "sub", "cannot create")):
            try:
                out = subprocess.run(
                    [sys.executable, "-c", _CHILD, str(target)],
                    capture_output=True,
                    text=True,
                    timeout=60,
                    env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
                )
            except OSError as e:
                pytest.skip(f"running as root and cannot start the child ({e})")
            if "PermissionError" in out.stderr and "setuid" in out.stderr:
                pytest.skip("running as root without the right to drop to user nobody")
            assert out.returncode == 2, out.stderr
            line = out.stdout.strip()
            assert line.startswith(str(target)) and what in line and "Permission denied" in line
            assert "\n" not in line
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)
        for p in sorted(base.rglob("*"), reverse=True):
            p.rmdir() if p.is_dir() else p.unlink()
        base.rmdir()


def test_importing_the_store_does_not_import_jax() -> None:
    """The CLI sets XLA flags before JAX is imported (docs/model.md §10); it may import the
    store."""
    code = "import sys, hcce.store; sys.exit('jax' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


def test_fork_copies_a_run_to_go_on_and_refuses_a_written_one(tmp_path) -> None:
    run = _create(tmp_path / "r")
    run.save_checkpoint(1, {"x": np.arange(3)}, {"epoch": 1})
    with pytest.raises(StoreError, match="being written by another process"):
        RunDir.fork(tmp_path / "r", tmp_path / "copy")  # its writer holds the lock
    assert not (tmp_path / "copy").exists()
    run.finish({"epochs": 1})
    _create(tmp_path / "empty").close()  # killed before its first epoch
    with pytest.raises(StoreError, match="no complete epoch"):
        RunDir.fork(tmp_path / "empty", tmp_path / "copy")
    RunDir.fork(tmp_path / "r", tmp_path / "copy")
    copy = RunDir.open(tmp_path / "copy")
    assert copy.status == "running" and copy.seed == 7 and copy.config_text == CONFIG
    assert copy.info["forked_from"]["epoch"] == 1
    assert np.array_equal(copy.load_latest().arrays["x"], np.arange(3))
    assert not (tmp_path / "copy" / "summary.json").exists()
    assert RunDir.open(tmp_path / "r").status == "finished"  # the source is only read
    RunDir.resume(tmp_path / "copy").close()  # and the copy resumes like any unfinished run


def test_same_config_ignores_top_level_and_dotted_keys() -> None:
    from hcce import store

    a = 'description = "a"\n[evaluation]\nenv = "native"\nlifetimes = 2\n'
    b = 'description = "b"\n[evaluation]\nlifetimes = 2\n'
    assert not store.same_config(a, b) and not store.same_config(a, b, ignore=("description",))
    assert store.same_config(a, b, ignore=("description", "evaluation.env"))
    assert not store.same_config(a, b.replace("2", "3"), ignore=("description", "evaluation.env"))
    # a dotted key whose table is absent, or not a table, leaves the rest compared
    assert store.same_config("x = 1\n", "x = 1\n", ignore=("evaluation.env", "x.y"))
    assert not store.same_config("[e]\nv = 1\n", "e = 1\n", ignore=("e.v",))
