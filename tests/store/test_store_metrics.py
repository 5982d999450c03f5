"""The SQLite metrics database: append, read back for plots, upsert after a resume."""

from __future__ import annotations

import contextlib
import math
import sqlite3

import numpy as np
import pytest

from hcce.store import Metrics, StoreError


def _stats(e: int) -> dict:
    return {
        "top": {"best": 0.1 * e, "mean": 0.05 * e, "median": 0.04, "diversity": 3.0,
                "distinct_ids_used": None},
        "A": {"best": 0.2 * e, "mean": 0.1, "median": 0.1, "diversity": 0.25,
              "distinct_ids_used": np.int64(6)},
    }  # fmt: skip


def _fill(db: Metrics, epochs: range) -> None:
    for e in epochs:
        db.append(
            e,
            _stats(e),
            {"t1": {"E_tr": 0.5 + e, "E_wm": 0.25}, "t2": {"E_tr": float("nan")}},
            evaluations=100 + e,
            assemblies=40,
            coverage=60 + e,
            best_score=0.1 * e,
            wall_time=1.5,
        )


def test_append_and_read_back(tmp_path) -> None:
    with Metrics(tmp_path / "m.sqlite") as db:
        _fill(db, range(4))
        top = db.species("top")
        np.testing.assert_array_equal(top["epoch"], [0, 1, 2, 3])
        np.testing.assert_allclose(top["best"], [0.0, 0.1, 0.2, 0.3])
        assert np.all(np.isnan(top["distinct_ids_used"]))  # the top has no level above
        np.testing.assert_array_equal(db.species("A")["distinct_ids_used"], [6, 6, 6, 6])
        assert db.species_names() == ["A", "top"]
        ep = db.epochs()
        np.testing.assert_array_equal(ep["evaluations"], [100, 101, 102, 103])
        np.testing.assert_array_equal(ep["wall_time"], [1.5] * 4)
        m = db.measure("E_tr", "t1")
        np.testing.assert_array_equal(m["value"], [0.5, 1.5, 2.5, 3.5])
        got = db.measures(2)
        assert got["t1"] == {"E_tr": 2.5, "E_wm": 0.25} and math.isnan(got["t2"]["E_tr"])
        assert db.species("nobody")["epoch"].shape == (0,)
    # readable by plain sqlite3, and read-only by the store
    with contextlib.closing(sqlite3.connect(tmp_path / "m.sqlite")) as conn:
        assert conn.execute("SELECT COUNT(*) FROM species").fetchone() == (8,)
    with Metrics(tmp_path / "m.sqlite", readonly=True) as ro:
        assert len(ro.rows("epochs")) == 4
        with pytest.raises(StoreError, match="cannot write epoch"):
            _fill(ro, range(4, 5))


def test_reappending_an_epoch_replaces_it(tmp_path) -> None:
    """After a resume the same epochs are appended again: no duplicates, last write wins."""
    with Metrics(tmp_path / "m.sqlite") as db:
        _fill(db, range(5))
        before = {t: db.rows(t) for t in ("epochs", "species", "measures")}
        db.truncate_after(2)
        assert list(db.epochs()["epoch"]) == [0, 1, 2]
        _fill(db, range(3, 5))
        _fill(db, range(2, 5))  # and again, without truncating
        after = {t: db.rows(t) for t in ("epochs", "species", "measures")}
        strip = [r[:-1] for r in before["epochs"]], [r[:-1] for r in after["epochs"]]
        assert strip[0] == strip[1]  # all but recorded_at
        assert before["species"] == after["species"] and before["measures"] == after["measures"]
        # a changed epoch replaces every one of its rows, including measures it no longer has
        db.append(4, {"A": _stats(4)["A"]}, {"t1": {"E_tr": 9.0}})
        assert db.measures(4) == {"t1": {"E_tr": 9.0}} and len(db.species("top")["epoch"]) == 4


def test_per_task_statistics(tmp_path) -> None:
    with Metrics(tmp_path / "m.sqlite") as db:
        db.append(0, {"CG2": {"t1": {"best": 0.5}, "t2": {"best": 0.25}}})
        assert db.species("CG2", "t1")["best"].tolist() == [0.5]
        assert db.species("CG2", "t2")["best"].tolist() == [0.25]
        assert db.species("CG2")["best"].shape == (0,)


def test_errors_name_the_database(tmp_path) -> None:
    with pytest.raises(StoreError, match=r"m.sqlite: metrics database is missing"):
        Metrics(tmp_path / "m.sqlite", readonly=True)
    with Metrics(tmp_path / "m.sqlite") as db, pytest.raises(StoreError, match="unknown epoch"):
        db.append(0, {}, evals=3)
    (tmp_path / "junk.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(StoreError, match=r"junk.sqlite: cannot use metrics database"):
        Metrics(tmp_path / "junk.sqlite")


@pytest.mark.parametrize("how", ["replaced", "removed"])
def test_a_database_replaced_under_a_run_stops_it(tmp_path, how) -> None:
    # `git stash` (or a sync tool) puts a new file at the path: SQLite would go on writing the
    # unlinked one it holds, and every later epoch would be lost. The next append says so.
    path = tmp_path / "m.sqlite"
    with Metrics(path) as db:
        _fill(db, range(2))
        copy = tmp_path / "copy.sqlite"
        copy.write_bytes(path.read_bytes())
        if how == "replaced":
            copy.replace(path)
        else:
            path.unlink()
        with pytest.raises(StoreError, match=r"m\.sqlite: was replaced or removed while this run"):
            _fill(db, range(2, 3))
    if how == "replaced":  # what the path holds is as it was: epochs 0 and 1
        with Metrics(path, readonly=True) as db:
            assert list(db.epochs()["epoch"]) == [0, 1]
