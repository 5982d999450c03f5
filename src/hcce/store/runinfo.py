"""What a run's ``run.json`` may hold, checked on every read, and the config's identity.

A run record is read by resume, replay, report and studies; a field of the wrong type (a hand
edit, a bad merge) must stop them with one line naming the file and the field, not turn into a
traceback deep in the CLI or, worse, be used as something else (a string iterated as a list).

The config identity is a SHA-256 of the resolved experiment's tables and values, ``epochs``
left out: the record keeps it from the start, so a resume sees an edited ``config.toml``
(``hcce resume --epochs`` changes the target, never the config, and stays allowed).
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path

from .errors import fail

STATUSES = ("running", "interrupted", "finished")  # interrupted: unfinished, like running
MAX_SEED = 2**63

# field -> allowed JSON types (None: null); required fields first.
REQUIRED = {"format": (str,), "format_version": (int,), "name": (str,), "seed": (int,)}
OPTIONAL = {
    "status": (str,),
    "hcce_version": (str,),
    "commit": (str,),
    "dirty": (bool, None),
    "versions": (dict,),
    "command": (list, str),
    "machine": (dict,),
    "started": (str,),
    "finished": (str, None),
    "backend": (dict,),
    "meta": (dict,),
    "resumes": (list,),
    "forked_from": (dict,),
    "config_sha256": (str,),
}
_NAMES = {str: "a string", int: "an integer", bool: "true or false", dict: "an object",
          list: "a list", None: "null"}  # fmt: skip


def _type_ok(value: object, allowed: tuple) -> bool:
    for t in allowed:
        if t is None and value is None:
            return True
        if t is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if t not in (None, int) and isinstance(value, t):
            return True
    return False


def _kind(value: object) -> str:
    for t in (bool, int, str, dict, list):
        if isinstance(value, t):
            return _NAMES[t]
    return "null" if value is None else type(value).__name__


def check(info: Mapping, path: Path) -> dict:
    """``info`` if it is a well-formed run record, else :class:`StoreError` naming the field."""
    for field, allowed in {**REQUIRED, **OPTIONAL}.items():
        if field not in info:
            if field in REQUIRED:
                raise fail(path, f"run record has no field {field!r}")
            continue
        value = info[field]
        if not _type_ok(value, allowed):
            want = " or ".join(_NAMES[t] for t in allowed)
            raise fail(path, f"field {field!r} must be {want}, got {_kind(value)} {value!r}"[:300])
    if not 0 <= info["seed"] < MAX_SEED:
        raise fail(path, f"field 'seed' must be in [0, 2**63), got {info['seed']}")
    if info.get("status", "running") not in STATUSES:
        raise fail(
            path, f"field 'status' must be one of {', '.join(STATUSES)}, got {info['status']!r}"
        )
    for i, entry in enumerate(info.get("resumes", [])):
        if not isinstance(entry, dict):
            raise fail(path, f"field 'resumes' entry {i} must be an object, got {_kind(entry)}")
    epochs = info.get("meta", {}).get("epochs")
    if epochs is not None and (not _type_ok(epochs, (int,)) or epochs < 0):
        raise fail(path, f"field 'meta.epochs' must be an integer >= 0, got {epochs!r}")
    return dict(info)


def config_identity(text: str) -> str:
    """SHA-256 of the config's tables and values without ``epochs`` (comments, layout and key
    order aside, so a run started from an experiment file matches its resolved text)."""
    table = tomllib.loads(text)
    table.pop("epochs", None)
    canonical = json.dumps(table, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()
