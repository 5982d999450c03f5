"""Experiments that compose: ``extends`` a base, ``--set KEY=VALUE`` overrides, one resolved
experiment (docs/experiments.md).

An experiment file may begin with ``extends = "NAME"`` (a shipped experiment) or ``extends =
"path/base.toml"`` (a file, relative to the one that names it). The base is read first, then
the file's tables are merged over it: a table merges key by key, any other value (a list
included) replaces the base's. ``replace = ["tasks", "species.CG1.fitness"]`` in a file makes
those tables replace the base's whole instead (a task the overlay drops must not survive).
``--set world.trials=12`` overrides go last, each value read as TOML (a bare word that is not
TOML is a string: ``--set evaluation.backend=jax``).

Every layer's keys are checked where they were written (an unknown key names its file and
line); the merged tables are then rendered as one TOML text, the *resolved* experiment, which
is what a run stores, what its identity is, and what workers and champions carry.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from hcce.brain.model import where
from hcce.experiments.spec import COMPOSE_KEYS, ExperimentError, check_keys

BUILTIN = "builtin"
MAX_DEPTH = 16


@dataclass(frozen=True)
class Layer:
    source: str  # a file, a shipped name (shipped:NAME) or "set" (an override)
    text: str
    data: dict


@dataclass(frozen=True)
class Resolved:
    """An experiment with its bases and overrides applied."""

    data: dict  # the merged tables (no extends, no replace)
    text: str  # ``data`` rendered as TOML: the resolved experiment
    layers: tuple[Layer, ...]  # base first, overrides last
    sets: tuple[str, ...]  # the --set overrides as given

    @property
    def chain(self) -> list[str]:
        """Where each layer came from, base first (``--set`` layers left out)."""
        return [layer.source for layer in self.layers if layer.source != "set"]

    @property
    def origin(self) -> tuple[tuple[str, str], ...]:
        """(source, text) of every layer, the last written first: where a key was set."""
        return tuple((layer.source, layer.text) for layer in reversed(self.layers))


def builtin_names() -> list[str]:
    folder = resources.files(__package__) / BUILTIN
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    file = resources.files(__package__) / BUILTIN / f"{name}.toml"
    if not file.is_file():
        known = ", ".join(builtin_names())
        raise ExperimentError(f"no shipped experiment {name!r} (shipped: {known})")
    return file.read_text(encoding="utf-8")


def is_path(name: str) -> bool:
    """A name with a slash or a ``.toml`` suffix is a file; anything else a shipped name."""
    return "/" in name or name.endswith(".toml") or name.startswith(".")


def _read(name: str, relative_to: Path | None) -> tuple[str, str]:
    """(source, text) of an experiment named by a path or a shipped name."""
    if name.startswith("shipped:"):
        name = name.split(":", 1)[1]
        return f"shipped:{name}", builtin_text(name)
    if is_path(name):
        path = Path(name)
        if relative_to is not None and not path.is_absolute():
            path = relative_to / path
        try:
            return str(path), path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ExperimentError(f"{path}: cannot read the experiment ({exc.strerror})") from None
    return f"shipped:{name}", builtin_text(name)


def _parse(source: str, text: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(" ".join(f"{source}: malformed TOML: {exc}".split())) from None


def _check_keys(layer: Layer) -> None:
    """Unknown keys of one layer, named where that layer wrote them."""
    check_keys(layer.data, layer.source, layer.text, layer=True)
    replace = layer.data.get("replace", [])
    if not isinstance(replace, list) or not all(isinstance(p, str) for p in replace):
        raise ExperimentError(
            f"{where(layer.source, layer.text, 'replace')}: replace must be a list of dotted "
            "table names"
        )


def _dotted(path: str) -> list[str]:
    """``species."distance->PPC".size`` -> its parts (quoted parts may hold dots)."""
    parts = re.findall(r'"([^"]*)"|([^.]+)', path)
    out = [quoted or bare for quoted, bare in parts]
    if not out or any(not p.strip() for p in out):
        raise ExperimentError(f"{path!r}: not a dotted key such as world.trials")
    return [p.strip() for p in out]


def merge(base: Mapping, over: Mapping, replace: Sequence[str] = (), at: str = "") -> dict:
    """``over`` merged onto ``base``: tables key by key, everything else replaced; a table
    whose dotted name is in ``replace`` is replaced whole."""
    out = dict(base)
    for key, value in over.items():
        name = f"{at}.{key}" if at else key
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict) and name not in replace:
            out[key] = merge(old, value, replace, name)
        else:
            out[key] = value
    return out


def _set_layer(item: str) -> Layer:
    key, sep, raw = item.partition("=")
    if not sep or not key.strip():
        raise ExperimentError(f"override {item!r}: expected KEY=VALUE, e.g. world.trials=12")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: a string
    parts = _dotted(key.strip())
    data: dict = {}
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return Layer("set", f"{key.strip()} = {raw}", data)


def layers_of(name: str, relative_to: Path | None = None) -> list[Layer]:
    """The layers of an experiment file or shipped name, base first."""
    chain: list[Layer] = []
    seen: set[str] = set()
    while True:
        source, text = _read(name, relative_to)
        if source in seen or len(chain) >= MAX_DEPTH:
            raise ExperimentError(f"{source}: extends itself (through {' < '.join(seen)})")
        seen.add(source)
        layer = Layer(source, text, _parse(source, text))
        _check_keys(layer)
        chain.append(layer)
        base = layer.data.get("extends")
        if base is None:
            return chain[::-1]
        if not isinstance(base, str) or not base:
            raise ExperimentError(
                f"{where(source, text, 'extends')}: extends must name an experiment or a file"
            )
        name = base
        if not source.startswith("shipped:"):
            relative_to = Path(source).parent
        elif is_path(base):
            raise ExperimentError(
                f"{where(source, text, 'extends')}: a shipped experiment extends shipped ones"
            )


def resolve_layers(layers: Sequence[Layer], sets: Sequence[str] = ()) -> Resolved:
    """Merge ``layers`` (base first) and the ``--set`` overrides into one experiment."""
    all_layers = [*layers, *(_set_layer(s) for s in sets)]
    if len(all_layers) == 1:  # a file on its own is its own resolved text, comments kept
        return Resolved(layers[0].data, layers[0].text, tuple(all_layers), ())
    data: dict = {}
    for layer in all_layers:
        body = {k: v for k, v in layer.data.items() if k not in COMPOSE_KEYS}
        data = merge(data, body, layer.data.get("replace", ()))
    top = layers[-1]
    if "name" not in top.data and not top.source.startswith("shipped:"):
        data["name"] = Path(top.source).stem  # a file's experiment is named after it
    chain = " < ".join(layer.source for layer in layers)
    header = [f"# resolved from {chain}"]
    header += [f"# --set {s}" for s in sets]
    return Resolved(data, "\n".join(header) + "\n" + dumps(data), tuple(all_layers), tuple(sets))


def resolve(name: str, sets: Sequence[str] = ()) -> Resolved:
    """An experiment file or shipped name, with its bases and ``sets`` applied."""
    return resolve_layers(layers_of(name), sets)


def from_text(text: str, source: str, sets: Sequence[str] = ()) -> Resolved:
    """A resolved experiment's text (a run's config.toml, a champion's record) with further
    ``sets``; a text that still names a base is resolved against the shipped ones."""
    layer = Layer(source, text, _parse(source, text))
    _check_keys(layer)
    base = layer.data.get("extends")
    layers = [*(layers_of(base) if isinstance(base, str) else []), layer]
    return resolve_layers(layers, sets)


# ---- TOML out --------------------------------------------------------------------------------
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters (DEL too) escaped."""
    out = []
    for char in text:
        if char in _ESCAPES:
            out.append(_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def _key(key: str) -> str:
    return key if _BARE.match(key) else _string(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else f"{text}.0"
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise ExperimentError(f"cannot write {value!r} ({type(value).__name__}) as TOML")


def dumps(data: Mapping, at: tuple[str, ...] = ()) -> str:
    """Tables as TOML: each table's plain values, then its sub-tables as [a.b] sections (what
    :mod:`tomllib` reads back as ``data``)."""
    lines = []
    plain = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    if at and (plain or not tables):
        lines.append("[" + ".".join(_key(k) for k in at) + "]")
    lines += [f"{_key(k)} = {_value(v)}" for k, v in plain.items()]
    out = "\n".join(lines)
    for key, table in tables.items():
        sub = dumps(table, (*at, key))
        out = f"{out}\n\n{sub}" if out else sub
    return out + ("\n" if not at else "")
