"""A run directory (docs/model.md §8): config, provenance, checkpoints, metrics, champion, summary.

::

    RUN/
      run.json          format version, hcce version, commit, seed, command, machine, times,
                        status ("running" | "interrupted" | "finished"), backend (with the
                        build class the run started on), resumes (each with its build
                        class), config identity  (written last)
      config.toml       the resolved experiment config, as given
      checkpoints/      epoch_000001.npz + epoch_000001.json, ...   (:mod:`.checkpoints`)
      metrics.sqlite    per-epoch statistics                         (:mod:`.metrics`)
      champion.npz      + champion.json                              (:mod:`.champion`)
      summary.json      written by :meth:`RunDir.finish`
      .lock             held (flock) by the one process writing the run

Nothing finished is ever lost: :meth:`RunDir.create` refuses a directory holding a finished
run, refuses an unfinished one unless asked to resume (and then only with the same config, in
tables and values, and seed), and refuses a non-empty directory that is not a run. A writer
holds an exclusive ``flock`` on ``.lock`` (released by the kernel if the process is killed),
so two processes cannot write one run.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import faults
from . import atomic, runinfo
from .checkpoints import Checkpoint, Checkpoints, KeepPolicy
from .errors import StoreError, fail
from .metrics import Metrics
from .provenance import command_line, machine, now, provenance

try:  # POSIX; elsewhere runs are not locked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

FORMAT = "hcce.run"
FORMAT_VERSION = 2  # 2: the backend and every resume record their build class
READABLE_VERSIONS = (1, 2)  # a version-1 run reads as "build unknown"
RUN_JSON, CONFIG, SUMMARY, METRICS = "run.json", "config.toml", "summary.json", "metrics.sqlite"
CHECKPOINTS, CHAMPION, LOCK = "checkpoints", "champion.npz", ".lock"
# what an interrupted create may leave before run.json exists: still counts as empty
_CREATE_LEFTOVERS = {CONFIG, LOCK}


def _check_toml(text: str, where: str) -> None:
    if not isinstance(text, str):
        raise StoreError(f"{where}: config must be TOML text, got {type(text).__name__}")
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise StoreError(" ".join(f"{where}: malformed TOML: {e}".split())) from e


def _latest(info: Mapping, key: str):
    """``key`` as a run record's latest epochs ran with: its last resume's that records it,
    else its start's (``backend``); None where neither does."""
    for entry in reversed(info.get("resumes") or []):
        if isinstance(entry, dict) and entry.get(key):
            return entry[key]
    backend = info.get("backend")
    return backend.get(key) if isinstance(backend, dict) else None


def latest_build(info: Mapping) -> dict | None:
    """The build class a run record's latest epochs ran on: its last resume's, else its
    start's; None where it records none (format version 1)."""
    return _latest(info, "build")


def latest_env(info: Mapping) -> str:
    """The step outside the brain a run record's latest epochs ran on (``xla`` or
    ``native``): its last resume's, else its start's. Records without one ran the XLA step:
    it was the only one then."""
    return _latest(info, "env") or "xla"


def same_config(old: str, new: str, ignore: tuple[str, ...] = ()) -> bool:
    """The same experiment: the same tables and values (comments and layout aside, so a
    run started from an experiment file resumes from its resolved text and back), the keys
    in ``ignore`` aside (``description``, or dotted into a table: ``evaluation.env``);
    malformed text only equals itself."""
    try:
        tables = [tomllib.loads(text) for text in (old, new)]
    except tomllib.TOMLDecodeError:
        return old == new
    for table in tables:
        for key in ignore:
            *path, last = key.split(".")
            node = table
            for part in path:
                node = node.get(part)
                if not isinstance(node, dict):
                    break
            else:
                node.pop(last, None)
    return tables[0] == tables[1]


def _is_run(path: Path) -> bool:
    return (path / RUN_JSON).is_file()


def _lock_holder(path: Path) -> int | str | None:
    """The PID holding ``path``'s run lock (``"unknown"`` where it wrote none); None when no
    process holds it. The kernel drops a flock when its process dies, so this is never stale."""
    lock = path / LOCK
    if fcntl is None or not lock.exists():
        return None
    try:
        with open(lock, "rb") as f:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                text = f.read(32).decode(errors="replace").strip()
                return int(text) if text.isdigit() else "unknown"
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    except OSError:
        pass
    return None


class RunDir:
    """An open run directory. Use :meth:`create`, :meth:`open` or :meth:`resume`."""

    def __init__(self, path: Path, info: dict, *, writable: bool, keep: KeepPolicy | None):
        self.path = Path(path)
        self.info = info
        self.writable = writable
        self.checkpoints = Checkpoints(self.path / CHECKPOINTS, keep)
        self._lock_fd: int | None = None
        self._metrics: Metrics | None = None

    # ---- opening -----------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | Path,
        config_text: str,
        name: str,
        *,
        seed: int,
        backend: Mapping | None = None,
        meta: Mapping | None = None,
        resume: bool = False,
        keep: KeepPolicy | None = None,
        resume_record: Mapping | None = None,
    ) -> RunDir:
        """Start a run in ``path`` (created if missing), or with ``resume=True`` continue the
        unfinished run there (same config text and seed required; a fresh start if ``path``
        holds no run). ``backend``: free-form record of the evaluation path (e.g. native
        kernel or JAX, devices, build class); ``meta``: anything else JSON-able;
        ``resume_record``: what a resume adds to its entry in ``resumes`` (its build class)."""
        path = Path(path)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise StoreError(f"{path}: seed must be an integer, got {seed!r}")
        if cls.check_target(path, config_text, seed, resume=resume):
            return cls.resume(path, keep=keep, record=resume_record)
        info = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            **provenance(),
            "name": name,
            "seed": int(seed),
            "command": command_line(),
            "machine": machine(),
            "started": now(),
            "finished": None,
            "status": "running",
            "backend": dict(backend or {}),
            "meta": dict(meta or {}),
            "resumes": [],
            "config_sha256": runinfo.config_identity(config_text),
        }
        atomic.dumps(info, path / RUN_JSON)  # refuse un-JSON-able meta before writing
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise fail(path, f"cannot create output directory ({e.strerror or e})") from e
        run = cls(path, info, writable=True, keep=keep)
        run._acquire()
        try:
            if _is_run(path):  # another process created one between our check and the lock
                raise fail(path, "another process started a run here meanwhile; refusing")
            atomic.sweep_temp_files(path)
            atomic.write_text(path / CONFIG, config_text)
            faults.point("run-json")
            atomic.write_json(path / RUN_JSON, info)  # last: from now on it is a run
        except BaseException:
            run.close()
            raise
        return run

    @staticmethod
    def check_target(path: str | Path, config_text: str, seed: int, *, resume: bool) -> bool:
        """The refusals of :meth:`create`, checked without writing anything (so a command can
        ask before it spends time): True when ``path`` holds the unfinished run to resume."""
        path = Path(path)
        _check_toml(config_text, f"{path / CONFIG}")
        if _is_run(path):
            info = RunDir._read_info(path)
            if info.get("status") == "finished":
                raise fail(
                    path,
                    "holds a finished run; refusing to overwrite it (choose another"
                    " output directory)",
                )
            if not resume:
                holder = _lock_holder(path)
                if holder is not None:
                    raise fail(path, f"run is in use by process {holder} (its lock is held)")
                raise fail(
                    path,
                    "holds an unfinished run; resume it (--resume) or choose "
                    "another output directory",
                )
            try:
                old_config = (path / CONFIG).read_text(encoding="utf-8")
            except OSError as e:
                raise fail(path / CONFIG, f"cannot read config ({e.strerror or e})") from e
            if not same_config(old_config, config_text) or info.get("seed") != int(seed):
                raise fail(
                    path,
                    "holds an unfinished run with a different config or seed; "
                    "refusing to resume it with this one",
                )
            return True
        if path.exists() and not path.is_dir():
            raise fail(path, "output path exists and is not a directory")
        if path.is_dir():
            leftovers = {p.name for p in path.iterdir()} - _CREATE_LEFTOVERS
            if any(atomic.TMP_MARK not in n for n in leftovers):
                raise fail(
                    path, "directory is not empty and holds no hcce run; refusing to write into it"
                )
        return False

    @classmethod
    def fork(
        cls,
        source: str | Path,
        path: str | Path,
        config_text: str | None = None,
        changes: tuple[str, ...] = (),
    ) -> None:
        """Copy run ``source`` (finished or not, but not being written) into the new directory
        ``path`` as an unfinished run that goes on from its last complete epoch: config,
        checkpoints and metrics are copied, the champion and summary are not, and run.json
        (written last) records where it came from. ``config_text``: the copy goes on under
        this config instead (``changes``: what changed, recorded). ``source`` is only read."""
        import contextlib
        import shutil
        import sqlite3

        if config_text is not None:
            _check_toml(config_text, str(Path(path) / CONFIG))
        src = cls.open(source)
        latest = src.latest_checkpoint()  # verified
        if latest is None:
            raise fail(src.path, "has no complete epoch to continue from")
        if src._locked_by_other():
            raise fail(src.path, "is being written by another process; continue it when it stops")
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise fail(path, "exists and is not empty; name a new directory to continue into")
        path.mkdir(parents=True, exist_ok=True)
        shutil.copytree(src.checkpoints.directory, path / CHECKPOINTS)
        atomic.sweep_temp_files(path / CHECKPOINTS)
        if (src.path / METRICS).is_file():
            uri = f"{(src.path / METRICS).resolve().as_uri()}?mode=ro"
            with (
                contextlib.closing(sqlite3.connect(uri, uri=True)) as a,
                contextlib.closing(sqlite3.connect(path / METRICS)) as b,
            ):
                a.backup(b)  # a consistent copy, whatever the source's journal holds
        atomic.write_text(path / CONFIG, src.config_text if config_text is None else config_text)
        info = {
            **src.info,
            "format_version": FORMAT_VERSION,
            "status": "running",
            "finished": None,
            # the build and env step its epochs last ran on (resumes are not copied)
            "backend": {
                **(src.info.get("backend") or {}),
                "build": src.build,
                "env": latest_env(src.info),
            },
            "resumes": [],
            "config_sha256": runinfo.config_identity(
                src.config_text if config_text is None else config_text
            ),
            "forked_from": {
                "path": str(src.path.resolve()),
                "epoch": latest,
                "at": now(),
                "changes": list(changes),
            },
        }
        atomic.write_json(path / RUN_JSON, info)  # last: from now on it is a run

    def _locked_by_other(self) -> bool:
        return _lock_holder(self.path) is not None

    @staticmethod
    def exists(path: str | Path) -> bool:
        """Whether ``path`` holds a run (its run.json)."""
        return _is_run(Path(path))

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """Open a run to read it (replay, plots, report); writes are refused."""
        path = Path(path)
        return cls(path, cls._read_info(path), writable=False, keep=None)

    @classmethod
    def resume(
        cls, path: str | Path, keep: KeepPolicy | None = None, record: Mapping | None = None
    ) -> RunDir:
        """Open an unfinished run to continue it (``hcce resume RUN``); ``record``: added to
        this resume's entry in ``resumes``."""
        path = Path(path)
        info = cls._read_info(path)
        if info.get("status") == "finished":  # before the lock: a finished run is not touched
            raise fail(path, "holds a finished run; there is nothing to resume")
        run = cls(path, info, writable=True, keep=keep)
        run._acquire()
        try:
            run._start_resume(record or {})
        except BaseException:
            run.close()
            raise
        return run

    def _start_resume(self, record: Mapping) -> None:
        # read under the lock: the run may have been finished since it was first looked at
        self.info = info = self._read_info(self.path)
        if info.get("status") == "finished":
            raise fail(self.path, "holds a finished run; there is nothing to resume")
        self.check_config_identity()
        atomic.sweep_temp_files(self.path)
        atomic.sweep_temp_files(self.checkpoints.directory)
        latest = self.checkpoints.epochs()
        info["resumes"] = [
            *info.get("resumes", []),
            {
                "time": now(),
                "command": command_line(),
                "from_checkpoint": latest[-1] if latest else None,
                "hostname": machine()["hostname"],
                **provenance(),
                **record,
            },
        ]
        info["format_version"] = FORMAT_VERSION
        info["status"] = "running"  # an interrupted run goes on
        self._write_info()

    def check_config_identity(self) -> None:
        """Refuse a config.toml edited since the run started (runs recorded before the
        identity was kept are not checked)."""
        recorded = self.info.get("config_sha256")
        if recorded is None:
            return
        text = self.config_text
        _check_toml(text, str(self.path / CONFIG))
        if runinfo.config_identity(text) != recorded:
            raise fail(
                self.path / CONFIG,
                "was changed since the run started (its settings no longer match run.json's "
                "config_sha256); a run goes on under the config it started with: restore it, "
                "or continue a copy in a new directory with the changed settings",
            )

    @staticmethod
    def _read_info(path: Path) -> dict:
        if not path.is_dir():
            raise fail(path, "no such run directory")
        if not _is_run(path):
            if (path / CONFIG).is_file() or (path / LOCK).exists():
                raise fail(
                    path,
                    f"the run never started (stopped before its {RUN_JSON} was written; nothing "
                    "of it was kept): start it again in this directory",
                )
            raise fail(path, f"not an hcce run directory (no {RUN_JSON})")
        info = atomic.read_json(path / RUN_JSON, "run record")
        if info.get("format") != FORMAT:
            raise fail(path / RUN_JSON, f"not a run record (format {info.get('format')!r})")
        if info.get("format_version") not in READABLE_VERSIONS:
            raise fail(
                path / RUN_JSON,
                f"run format version {info.get('format_version')!r}, this hcce reads "
                f"versions {', '.join(map(str, READABLE_VERSIONS))}",
            )
        return runinfo.check(info, path / RUN_JSON)

    def _acquire(self) -> None:
        try:
            fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise fail(self.path, f"output directory is not writable ({e.strerror or e})") from e
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                holder = _lock_holder(self.path)
                who = f"process {holder}" if holder is not None else "another process"
                raise fail(self.path, f"run is in use by {who} (its lock is held)") from e
            # who holds it, for the message another process gets (not part of the lock)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def close(self) -> None:
        """Close the metrics database and release the lock (idempotent)."""
        if self._metrics is not None:
            self._metrics.close()
            self._metrics = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- what the run is ----------------------------------------------------------------
    @property
    def seed(self) -> int:
        return int(self.info["seed"])

    @property
    def name(self) -> str:
        return str(self.info.get("name"))

    @property
    def status(self) -> str:
        return str(self.info.get("status"))

    @property
    def build(self) -> dict | None:
        """The build class the run's latest epochs ran on (:func:`latest_build`)."""
        return latest_build(self.info)

    @property
    def config_text(self) -> str:
        try:
            return (self.path / CONFIG).read_text(encoding="utf-8")
        except OSError as e:
            raise fail(self.path / CONFIG, f"cannot read config ({e.strerror or e})") from e

    @property
    def config(self) -> dict:
        text = self.config_text
        _check_toml(text, str(self.path / CONFIG))
        return tomllib.loads(text)

    @property
    def champion_path(self) -> Path:
        return self.path / CHAMPION

    def summary(self) -> dict | None:
        p = self.path / SUMMARY
        return atomic.read_json(p, "summary") if p.exists() else None

    # ---- writing ------------------------------------------------------------------------
    def _check_writable(self) -> None:
        if not self.writable or self._lock_fd is None:
            raise fail(self.path, "run is open read-only (or closed); refusing to write")
        if self.status == "finished":
            raise fail(self.path, "run is finished; refusing to write into it")

    def _write_info(self) -> None:
        atomic.write_json(self.path / RUN_JSON, self.info)

    def check_target_epochs(self, epochs: int) -> None:
        """Refuse an epoch target below the epochs already complete (read-only: ``hcce resume``
        asks before anything starts, :meth:`set_target_epochs` again under the lock)."""
        done = self.latest_checkpoint() or 0
        if epochs < done:
            raise fail(
                self.path, f"{done} epochs are complete already; a target of {epochs} is fewer"
            )

    def set_target_epochs(self, epochs: int) -> None:
        """Record a new epoch target of an unfinished run (``hcce resume --epochs``), so later
        resumes keep it."""
        self._check_writable()
        self.check_target_epochs(epochs)
        self.info.setdefault("meta", {})["epochs"] = int(epochs)
        self._write_info()

    def metrics(self) -> Metrics:
        """The metrics database (writable for a writer, read-only otherwise)."""
        if self._metrics is None:
            self._metrics = Metrics(self.path / METRICS, readonly=not self.writable)
        return self._metrics

    def save_checkpoint(self, epoch: int, arrays: Mapping[str, object], meta: Mapping) -> Path:
        self._check_writable()
        return self.checkpoints.save(epoch, arrays, meta)

    def load_checkpoint(self, epoch: int) -> Checkpoint:
        return self.checkpoints.load(epoch)

    def latest_checkpoint(self) -> int | None:
        """The newest complete, checksum-valid epoch; raises naming a damaged one."""
        return self.checkpoints.latest()

    def load_latest(self) -> Checkpoint | None:
        return self.checkpoints.load_latest()

    def mark_interrupted(self) -> None:
        """Say in run.json that the run was stopped by its user (Ctrl-C); its complete
        epochs stay, and a resume sets it running again."""
        if self.writable and self._lock_fd is not None and self.status == "running":
            self.info = {**self.info, "status": "interrupted"}
            self._write_info()

    def finish(self, summary: Mapping | None = None) -> None:
        """Write ``summary.json`` and mark the run finished; it can then never be
        overwritten or resumed. Releases the lock."""
        self._check_writable()
        epochs = self.checkpoints.epochs()
        body = {
            "name": self.name,
            "seed": self.seed,
            "last_checkpoint": epochs[-1] if epochs else None,
            **dict(summary or {}),
        }
        atomic.write_json(self.path / SUMMARY, body)
        faults.point("finish")
        self.info = {**self.info, "status": "finished", "finished": now()}
        self._write_info()
        self.close()

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r}, status={self.status!r})"
