"""The metrics database ``<run>/metrics.sqlite`` (docs/model.md §6, §8): what each epoch logged.

Tables (one row per key; ``task`` is ``""`` for a statistic over all tasks, e.g. eq. (1)'s
product fitness):

* ``epochs(epoch, evaluations, assemblies, coverage, best_score, wall_time, recorded_at)``
* ``species(epoch, species, task, best, mean, median, diversity, distinct_ids_used)``
* ``measures(epoch, task, measure, value)``: the measures of the epoch's best assembly

:meth:`Metrics.append` writes one epoch in **one transaction** after deleting whatever that
epoch had, so re-appending an epoch after a resume replaces it instead of duplicating it, and a
kill leaves either the old epoch or the new one. Reads return plain Python and numpy arrays
(``NaN`` for a missing value) for plotting. ``epoch`` is the engine log's 0-based index.
"""

from __future__ import annotations

import math
import os
import sqlite3
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .errors import fail
from .provenance import now

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS info (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS epochs (
    epoch INTEGER PRIMARY KEY, evaluations INTEGER, assemblies INTEGER, coverage INTEGER,
    best_score REAL, wall_time REAL, recorded_at TEXT);
CREATE TABLE IF NOT EXISTS species (
    epoch INTEGER NOT NULL, species TEXT NOT NULL, task TEXT NOT NULL DEFAULT '',
    best REAL, mean REAL, median REAL, diversity REAL, distinct_ids_used INTEGER,
    PRIMARY KEY (epoch, species, task));
CREATE TABLE IF NOT EXISTS measures (
    epoch INTEGER NOT NULL, task TEXT NOT NULL, measure TEXT NOT NULL, value REAL,
    PRIMARY KEY (epoch, task, measure));
"""
_TABLES = ("epochs", "species", "measures")
STAT_COLUMNS = ("best", "mean", "median", "diversity", "distinct_ids_used")
EPOCH_COLUMNS = ("evaluations", "assemblies", "coverage", "best_score", "wall_time")


def _file_identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino


def db_value(v: object) -> float | int | None:
    """SQLite stores NaN as NULL anyway; say so explicitly, and keep ints as ints."""
    if v is None:
        return None
    if isinstance(v, bool | np.bool_):
        return int(v)
    if isinstance(v, int | np.integer):
        return int(v)
    f = float(v)  # type: ignore[arg-type]
    return None if math.isnan(f) else f


class Metrics:
    """One run's metrics database; a context manager (closes the connection)."""

    def __init__(self, path: Path, *, readonly: bool = False) -> None:
        self.path = Path(path)
        try:
            if readonly:
                if not self.path.is_file():
                    raise fail(self.path, "metrics database is missing")
                uri = self.path.resolve().as_uri() + "?mode=ro"  # as_uri escapes ? and #
                self.conn = sqlite3.connect(uri, uri=True)
            else:
                self.conn = sqlite3.connect(self.path)
                with self.conn:
                    self.conn.executescript(_SCHEMA)
                    self.conn.execute(
                        "INSERT OR IGNORE INTO info VALUES ('schema_version', ?)",
                        (str(SCHEMA_VERSION),),
                    )
            self._file = _file_identity(self.path)  # the file SQLite holds open
            row = self.conn.execute(
                "SELECT value FROM info WHERE key = 'schema_version'"
            ).fetchone()
        except sqlite3.Error as e:
            raise fail(self.path, f"cannot use metrics database ({e})") from e
        if row is None or row[0] != str(SCHEMA_VERSION):
            raise fail(
                self.path, f"metrics schema version {row and row[0]!r}, expected {SCHEMA_VERSION}"
            )

    def close(self) -> None:
        self.conn.close()

    def _check_same_file(self) -> None:
        # SQLite writes through the file it opened: were the path replaced or removed under a
        # running run (a `git stash` or checkout, a sync tool), its epochs would go on into a
        # file nobody reads. Stop instead: every complete epoch's checkpoint is kept.
        if _file_identity(self.path) != self._file:
            raise fail(
                self.path,
                "was replaced or removed while this run was writing it (another program "
                "touched the run directory); stopped so that no epoch's metrics are lost",
            )

    def __enter__(self) -> Metrics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def append(
        self,
        epoch: int,
        species: Mapping[str, Mapping[str, object]],
        measures: Mapping[str, Mapping[str, float]] | None = None,
        **epoch_values: object,
    ) -> None:
        """Write (or replace) epoch ``epoch`` in one transaction.

        ``species``: ``{name: {best, mean, median, diversity, distinct_ids_used}}``, or
        ``{name: {task: {...}}}`` for per-task statistics. ``measures``: ``{task: {name:
        value}}`` of the best assembly. ``epoch_values``: any of :data:`EPOCH_COLUMNS`.
        """
        unknown = set(epoch_values) - set(EPOCH_COLUMNS)
        if unknown:
            raise fail(self.path, f"unknown epoch column {sorted(unknown)[0]!r}")
        rows = []
        for name, stats in species.items():
            per_task = stats if all(isinstance(v, Mapping) for v in stats.values()) else None
            for task, st in (per_task or {"": stats}).items():
                rows.append(
                    (epoch, name, task, *(db_value(st.get(c)) for c in STAT_COLUMNS))  # type: ignore[union-attr]
                )
        mrows = [
            (epoch, task, m, db_value(v))
            for task, ms in (measures or {}).items()
            for m, v in ms.items()
        ]
        evals = tuple(db_value(epoch_values.get(c)) for c in EPOCH_COLUMNS)
        self._check_same_file()
        try:
            with self.conn:  # one transaction: all of the epoch or none of it
                for table in _TABLES:
                    self.conn.execute(f"DELETE FROM {table} WHERE epoch = ?", (epoch,))
                self.conn.execute(
                    "INSERT INTO epochs VALUES (?, ?, ?, ?, ?, ?, ?)", (epoch, *evals, now())
                )
                self.conn.executemany("INSERT INTO species VALUES (?,?,?,?,?,?,?,?)", rows)
                self.conn.executemany("INSERT INTO measures VALUES (?,?,?,?)", mrows)
        except sqlite3.Error as e:
            raise fail(self.path, f"cannot write epoch {epoch} ({e})") from e

    def truncate_after(self, epoch: int) -> None:
        """Forget every epoch after ``epoch`` (a resume from an earlier checkpoint)."""
        try:
            with self.conn:
                for table in _TABLES:
                    self.conn.execute(f"DELETE FROM {table} WHERE epoch > ?", (epoch,))
        except sqlite3.Error as e:
            raise fail(self.path, f"cannot truncate after epoch {epoch} ({e})") from e

    def _query(self, sql: str, args: tuple = ()) -> list[tuple]:
        try:
            return self.conn.execute(sql, args).fetchall()
        except sqlite3.Error as e:
            raise fail(self.path, f"cannot read metrics ({e})") from e

    def epochs(self) -> dict[str, np.ndarray]:
        """Per epoch: ``epoch`` (int) and each of :data:`EPOCH_COLUMNS` (float, NaN missing)."""
        rows = self._query(f"SELECT epoch, {', '.join(EPOCH_COLUMNS)} FROM epochs ORDER BY epoch")
        return _columns(("epoch", *EPOCH_COLUMNS), rows)

    def species_names(self) -> list[str]:
        return [r[0] for r in self._query("SELECT DISTINCT species FROM species ORDER BY species")]

    def species(self, name: str, task: str = "") -> dict[str, np.ndarray]:
        """One species' statistics per epoch, as arrays keyed by column."""
        rows = self._query(
            f"SELECT epoch, {', '.join(STAT_COLUMNS)} FROM species "
            "WHERE species = ? AND task = ? ORDER BY epoch",
            (name, task),
        )
        return _columns(("epoch", *STAT_COLUMNS), rows)

    def measure(self, measure: str, task: str) -> dict[str, np.ndarray]:
        """``{"epoch", "value"}``: one measure of each epoch's best assembly."""
        rows = self._query(
            "SELECT epoch, value FROM measures WHERE task = ? AND measure = ? ORDER BY epoch",
            (task, measure),
        )
        return _columns(("epoch", "value"), rows)

    def measures(self, epoch: int) -> dict[str, dict[str, float]]:
        """``{task: {measure: value}}`` of one epoch's best assembly."""
        out: dict[str, dict[str, float]] = {}
        for task, m, v in self._query(
            "SELECT task, measure, value FROM measures WHERE epoch = ? ORDER BY task, measure",
            (epoch,),
        ):
            out.setdefault(task, {})[m] = math.nan if v is None else v
        return out

    def rows(self, table: str) -> list[tuple]:
        """Every row of ``table``, sorted by key (for exact comparisons in tests)."""
        if table not in _TABLES:
            raise fail(self.path, f"no table {table!r}")
        return self._query(f"SELECT * FROM {table} ORDER BY 1, 2, 3")


def _columns(names: tuple[str, ...], rows: list[tuple]) -> dict[str, np.ndarray]:
    cols = list(zip(*rows, strict=True)) if rows else [() for _ in names]
    out = {"epoch": np.asarray(cols[0], dtype=np.int64)}
    for n, c in zip(names[1:], cols[1:], strict=True):
        out[n] = np.asarray([np.nan if v is None else v for v in c], dtype=np.float64)
    return out
