"""Atomic, checksummed per-epoch checkpoints in ``<run>/checkpoints/`` (docs/model.md §2, §8).

Epoch ``k`` is two files:

* ``epoch_00000k.npz``: the arrays (data only, :mod:`.npzio`), written atomically;
* ``epoch_00000k.json``: the *record*, written atomically **after** the ``.npz``: format
  version, provenance, the caller's meta, the ``.npz``'s size and SHA-256 and each array's
  dtype and shape, and a checksum of the record itself.

The record is the commit mark. An ``.npz`` without a record is an epoch a kill interrupted:
it does not count and is overwritten or swept. A record whose ``.npz`` (or itself) fails its
checksum is *corruption*: :meth:`Checkpoints.latest` raises, naming the file, instead of
silently falling back to an older epoch.

Retention (:class:`KeepPolicy`): by default every checkpoint is kept (a paper-scale ecosystem
is about 0.6 MB an epoch); ``KeepPolicy(last=3, every=10)`` keeps the three newest and every
tenth. The newest is never removed.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import faults
from . import atomic, npzio
from .errors import StoreError, fail
from .provenance import provenance

FORMAT = "hcce.store.checkpoint"
FORMAT_VERSION = 1
_NAME = re.compile(r"^epoch_(\d{6,})\.(json|npz)$")


@dataclass(frozen=True)
class KeepPolicy:
    """Which complete checkpoints survive pruning: the ``last`` newest (``None``: all) and
    every epoch divisible by ``every`` (``None``: none extra)."""

    last: int | None = None
    every: int | None = None

    def __post_init__(self) -> None:
        for name in ("last", "every"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise StoreError(
                    f"KeepPolicy: {name} must be a positive integer or None, got {v!r}"
                )

    def keep(self, epochs: list[int]) -> set[int]:
        epochs = sorted(epochs)
        if self.last is None:
            return set(epochs)
        kept = set(epochs[-self.last :])
        if self.every is not None:
            kept |= {e for e in epochs if e % self.every == 0}
        return kept


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """One loaded checkpoint: its arrays exactly as saved, the caller's meta, its files."""

    epoch: int
    arrays: dict[str, np.ndarray]
    meta: dict
    path: Path
    record: dict


class Checkpoints:
    """The checkpoints of one run directory."""

    def __init__(self, directory: Path, keep: KeepPolicy | None = None) -> None:
        self.directory = Path(directory)
        self.keep = keep or KeepPolicy()

    def npz_path(self, epoch: int) -> Path:
        return self.directory / f"epoch_{epoch:06d}.npz"

    def record_path(self, epoch: int) -> Path:
        return self.directory / f"epoch_{epoch:06d}.json"

    def _scan(self) -> tuple[list[int], list[int]]:
        """(epochs with a record, epochs with an .npz), ascending."""
        rec, npz = set(), set()
        if self.directory.is_dir():
            for p in self.directory.iterdir():
                m = _NAME.match(p.name)
                if m:
                    (rec if m.group(2) == "json" else npz).add(int(m.group(1)))
        return sorted(rec), sorted(npz)

    def epochs(self) -> list[int]:
        """Epochs with a complete (committed) checkpoint, ascending; not verified."""
        return self._scan()[0]

    def save(self, epoch: int, arrays: Mapping[str, object], meta: Mapping | None = None) -> Path:
        """Write epoch ``epoch`` atomically; returns the ``.npz`` path. Re-saving an epoch
        first withdraws its old record, so a kill in between cannot pair old and new."""
        if isinstance(epoch, bool) or not isinstance(epoch, int | np.integer) or epoch < 0:
            raise fail(self.directory, f"checkpoint epoch must be an integer >= 0, got {epoch!r}")
        epoch = int(epoch)
        npz, rec = self.npz_path(epoch), self.record_path(epoch)
        arrays = npzio.check_arrays(arrays, npz)
        meta = dict(meta or {})
        atomic.dumps(meta, rec)  # refuse un-JSON-able meta before touching any file
        self.directory.mkdir(parents=True, exist_ok=True)
        if rec.exists():
            rec.unlink()
            atomic.fsync_dir(self.directory)
        data = npzio.to_bytes(arrays)
        atomic.write_bytes(npz, data, before_rename=lambda: faults.point("npz-temp", epoch))
        faults.point("npz-record", epoch)
        record = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            **provenance(),
            "epoch": epoch,
            "file": npz.name,
            "size": len(data),
            "sha256": atomic.sha256(data),
            "arrays": npzio.describe(arrays),
            "meta": meta,
        }
        atomic.write_json(rec, atomic.seal(record))
        self.prune()
        return npz

    def read_record(self, epoch: int) -> dict:
        path = self.record_path(epoch)
        record = atomic.check_seal(atomic.read_json(path, "checkpoint record"), path, "record")
        if record.get("format") != FORMAT:
            raise fail(path, f"not a checkpoint record (format {record.get('format')!r})")
        if record.get("format_version") != FORMAT_VERSION:
            raise fail(
                path,
                f"checkpoint format version {record.get('format_version')!r}, "
                f"this hcce reads version {FORMAT_VERSION}",
            )
        if record.get("epoch") != epoch or record.get("file") != self.npz_path(epoch).name:
            raise fail(path, f"record describes epoch {record.get('epoch')!r}, not {epoch}")
        return record

    def _checked_bytes(self, epoch: int, record: dict) -> bytes:
        npz = self.npz_path(epoch)
        try:
            data = npz.read_bytes()
        except FileNotFoundError as e:
            raise fail(npz, "checkpoint data is missing (its record exists)") from e
        except OSError as e:
            raise fail(npz, f"cannot read checkpoint ({e.strerror or e})") from e
        if len(data) != record.get("size") or atomic.sha256(data) != record.get("sha256"):
            raise fail(
                npz,
                f"checksum mismatch ({len(data)} bytes, record says {record.get('size')}): the "
                "checkpoint is truncated or corrupted; refusing it. Delete it and its .json "
                "to fall back to an earlier epoch",
            )
        return data

    def verify(self, epoch: int) -> None:
        """Raise :class:`StoreError` naming the file if epoch ``epoch`` is damaged."""
        self._checked_bytes(epoch, self.read_record(epoch))

    def load(self, epoch: int) -> Checkpoint:
        """Epoch ``epoch``'s arrays and meta, bit-identical to what was saved."""
        record = self.read_record(epoch)
        npz = self.npz_path(epoch)
        arrays = npzio.from_bytes(self._checked_bytes(epoch, record), npz)
        npzio.check_described(arrays, record.get("arrays", {}), npz)
        return Checkpoint(epoch, arrays, dict(record.get("meta", {})), npz, record)

    def latest(self) -> int | None:
        """The newest committed epoch, verified; ``None`` if there is none. A damaged newest
        checkpoint raises rather than yielding an older one."""
        epochs = self.epochs()
        if not epochs:
            return None
        self.verify(epochs[-1])
        return epochs[-1]

    def load_latest(self) -> Checkpoint | None:
        epochs = self.epochs()
        return self.load(epochs[-1]) if epochs else None

    def prune(self) -> None:
        """Apply the keep policy; drop uncommitted ``.npz`` files older than the newest."""
        rec, npz = self._scan()
        if not rec:
            return
        kept = self.keep.keep(rec)
        for e in rec:
            if e not in kept:
                # the record goes first: a kill in between leaves an uncommitted .npz
                with contextlib.suppress(FileNotFoundError):
                    self.record_path(e).unlink()
                with contextlib.suppress(FileNotFoundError):
                    self.npz_path(e).unlink()
        for e in set(npz) - set(rec):
            if e < rec[-1]:
                with contextlib.suppress(FileNotFoundError):
                    self.npz_path(e).unlink()
        atomic.fsync_dir(self.directory)
