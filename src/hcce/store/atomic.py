"""Crash-safe file writes: temp file in the same directory, fsync, ``os.replace``, fsync dir.

A reader therefore sees either the old file or the complete new one, never a torn one, even
after SIGKILL or a power cut. Temp files are named ``.<name>.tmp.<pid>.<random>`` so that a
later writer holding the run's lock can sweep the ones a killed process left behind.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path

from .errors import fail

TMP_MARK = ".tmp."


def fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on directories; the rename is still atomic
    finally:
        os.close(fd)


def write_bytes(path: Path, data: bytes, before_rename: Callable[[], None] | None = None) -> None:
    """Write ``data`` to ``path`` atomically (see module docstring); ``before_rename`` is
    called with the temp file complete and not yet renamed (a kill point, :mod:`hcce.faults`)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}.{secrets.token_hex(4)}")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if before_rename is not None:
            before_rename()
        os.replace(tmp, path)
    except OSError as e:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise fail(path, f"cannot write ({e.strerror or e})") from e
    fsync_dir(path.parent)


def check_writable(directory: Path) -> None:
    """Refuse, naming ``directory``, a place where this process cannot create files (created
    if missing). Tried by creating one: permission bits say nothing for root or on a
    read-only mount."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(directory, f"cannot create directory ({e.strerror or e})") from e
    probe = directory / f".probe{TMP_MARK}{os.getpid()}.{secrets.token_hex(4)}"
    try:
        with open(probe, "xb"):
            pass
        probe.unlink()
    except OSError as e:
        raise fail(directory, f"is not writable ({e.strerror or e})") from e


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def dumps(obj: object, path: Path) -> str:
    """Strict JSON (no NaN/Infinity, which other readers reject), stable key order."""
    try:
        return json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as e:
        raise fail(path, f"metadata is not plain JSON ({e})") from e


def write_json(path: Path, obj: object) -> None:
    write_text(path, dumps(obj, path))


def read_json(path: Path, what: str = "file") -> dict:
    """A JSON object from ``path``; missing, unreadable or malformed -> :class:`StoreError`."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise fail(path, f"{what} is missing") from e
    except (OSError, UnicodeDecodeError) as e:
        raise fail(path, f"cannot read {what} ({e})") from e
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise fail(path, f"corrupt {what}: {e.msg} at line {e.lineno} column {e.colno}") from e
    if not isinstance(obj, dict):
        raise fail(path, f"corrupt {what}: expected a JSON object")
    return obj


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sweep_temp_files(directory: Path) -> list[Path]:
    """Remove temp files a killed writer left in ``directory``; call only under the lock."""
    removed = []
    if not directory.is_dir():
        return removed
    for p in directory.iterdir():
        if p.name.startswith(".") and TMP_MARK in p.name and p.is_file():
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed


SEAL = "record_sha256"


def _canonical(obj: dict) -> bytes:
    body = {k: v for k, v in obj.items() if k != SEAL}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def seal(obj: dict) -> dict:
    """``obj`` plus the SHA-256 of its own canonical JSON, so a flipped byte that still parses
    (a digit in a number, a letter in a name) is caught too."""
    return {**obj, SEAL: sha256(_canonical(obj))}


def check_seal(obj: dict, path: Path, what: str) -> dict:
    if obj.get(SEAL) != sha256(_canonical(obj)):
        raise fail(path, f"corrupt {what}: its checksum does not match its contents")
    return {k: v for k, v in obj.items() if k != SEAL}
