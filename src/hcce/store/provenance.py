"""Where a result came from (model.md §8): hcce version, code commit, machine, library versions.

The commit is best effort: ``git rev-parse HEAD`` in the tree that holds *this package's*
source, accepted only if git tracks the package there (so a wheel installed inside some other
repository does not report that repository's commit); otherwise ``"unknown"``.
"""

from __future__ import annotations

import datetime as _dt
import functools
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from .. import __version__
from ..host import cpu_model

_PACKAGE_DIR = Path(__file__).resolve().parent.parent
_VERSIONED = ("numpy", "jax", "jaxlib")


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(_PACKAGE_DIR), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.cache
def git_info() -> dict:
    """``{"commit": sha or "unknown", "dirty": bool or None}`` for this package's source."""
    if _git("ls-files", "--error-unmatch", "__init__.py") is None:
        return {"commit": "unknown", "dirty": None}
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".")
    return {
        "commit": commit or "unknown",
        "dirty": None if status is None else bool(status),
    }


@functools.cache
def _versions() -> dict[str, str | None]:
    """hcce, Python and the numeric libraries (bit-identity is promised per XLA version)."""
    out: dict[str, str | None] = {"hcce": __version__, "python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)  # reads metadata; does not import jax
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def versions() -> dict[str, str | None]:
    return dict(_versions())


@functools.cache
def _machine() -> dict:
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": cpu_model(),
        "cpu_count": os.cpu_count(),
        "hostname": platform.node(),
    }


def machine() -> dict:
    """Platform, CPU model and count, host name (read once per process)."""
    return dict(_machine())


def now() -> str:
    """UTC time, ISO 8601, second resolution."""
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


def command_line() -> list[str]:
    return [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]]


def provenance() -> dict:
    """The block every file format of the store carries."""
    git = git_info()
    return {
        "hcce_version": __version__,
        "commit": git["commit"],
        "dirty": git["dirty"],
        "versions": versions(),
    }
