"""The run store's one error type: bad or damaged files, refused writes.

Every message is one line and names the file (or directory) at fault, so the CLI can print it
as is and exit with code 2.
"""

from __future__ import annotations

from pathlib import Path

from hcce.errors import HcceError


class StoreError(HcceError):
    """A run directory, checkpoint, metrics database or champion file cannot be used."""


def fail(path: object, problem: str) -> StoreError:
    """``StoreError("<path>: <problem>")``, newlines flattened so the message stays one line."""
    where = str(path) if isinstance(path, str | Path) else repr(path)
    text = f"{where}: {problem}"
    return StoreError(" ".join(text.split()))
