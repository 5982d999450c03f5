"""Model files (TOML): which agents exist, their grids, sensor arrays, links, the motor agent.

docs/model.md §1, §3, §7. A model is data; it becomes a :class:`hcce.neural.NetworkSpec`::

    format_version = 1
    motor = "SC"
    links = ["distance->PPC", "light->PPC", "PPC->M1", "M1->SC", "distance->SC"]

    [agents.PPC]
    e_grid = [5, 5]        # (columns, rows) of excitatory neurons
    i_grid = [3, 3]

    [sensors]              # optional; default: distance, light, reward, 8 each
    distance = 8

    [neural]               # optional overrides of hcce.neural.NeuralConfig
    readout = "push_pull"

Errors name the file, the line where the offending item is written, and what is wrong.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from hcce.errors import HcceError
from hcce.neural.config import NeuralConfig
from hcce.neural.spec import (
    DEFAULT_SENSORS,
    AgentSpec,
    LinkSpec,
    NetworkSpec,
    NetworkSpecError,
    SensorSpec,
)

FORMAT_VERSION = 1


class ModelFileError(HcceError):
    """A model file that cannot be used; the one-line message names file, line and problem."""


def line_of(text: str, needle: str) -> int | None:
    """1-based line of the first occurrence of ``needle`` in ``text`` (for error messages)."""
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return number
    return None


def where(source: str, text, needle: str) -> str:
    """``source:line`` of ``needle`` in ``text``. ``text`` may also be layers of a composed
    file, ``((source, text), ...)`` with the last written first: the first layer holding
    ``needle`` is where it was set."""
    if isinstance(text, tuple):
        for layer_source, layer_text in text:
            line = line_of(layer_text, needle)
            if line:
                return f"{layer_source}:{line}"
        return source
    line = line_of(text, needle) if text else None
    return f"{source}:{line}" if line else source


def parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # its message carries "(at line L, column C)"
        raise ModelFileError(f"{source}: malformed TOML: {exc}") from None


def _grid(value: Any, label: str, source: str) -> tuple[int, int]:
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise ModelFileError(f"{source}: {label} must be two integers [columns, rows]")
    return (value[0], value[1])


def model_from_dict(data: dict[str, Any], source: str = "<model>", text: str = "") -> NetworkSpec:
    """Build and validate the network of a parsed model table."""
    known = {"format_version", "motor", "links", "agents", "sensors", "neural", "name"}
    for key in data:
        if key not in known:
            raise ModelFileError(f"{where(source, text, key)}: unknown model key {key!r}")
    version = data.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{source}: model format_version {version!r} is not {FORMAT_VERSION}")
    agents_table = data.get("agents")
    if not isinstance(agents_table, dict) or not agents_table:
        raise ModelFileError(f"{source}: a model needs an [agents.NAME] table per agent")
    agents = []
    for name, table in agents_table.items():
        at = where(source, text, f"agents.{name}")
        if not isinstance(table, dict) or set(table) - {"e_grid", "i_grid"}:
            raise ModelFileError(f"{at}: agent {name!r} takes exactly e_grid and i_grid")
        if "e_grid" not in table or "i_grid" not in table:
            raise ModelFileError(f"{at}: agent {name!r} needs e_grid and i_grid")
        e = _grid(table["e_grid"], f"agent {name!r} e_grid", at)
        i = _grid(table["i_grid"], f"agent {name!r} i_grid", at)
        agents.append((name, e, i, at))
    sensors_table = data.get("sensors", dict(DEFAULT_SENSORS))
    links = data.get("links", [])
    if not isinstance(links, list) or not all(isinstance(x, str) for x in links):
        raise ModelFileError(f"{source}: links must be a list of 'SOURCE->TARGET' strings")
    neural = data.get("neural", {})
    try:
        config = NeuralConfig(**_coerce_config(neural))
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{where(source, text, '[neural]')}: {exc}") from None
    try:
        specs = tuple(AgentSpec(n, e, i) for n, e, i, _ in agents)
        sensors = tuple(SensorSpec(n, s) for n, s in sensors_table.items())
        link_specs = []
        for link in links:
            parts = link.split("->")
            if len(parts) != 2 or not all(p.strip() for p in parts):
                raise ModelFileError(
                    f"{where(source, text, link)}: link {link!r} is not 'SOURCE->TARGET'"
                )
            link_specs.append(LinkSpec(parts[0].strip(), parts[1].strip()))
        return NetworkSpec(
            agents=specs,
            links=tuple(link_specs),
            sensors=sensors,
            motor=data.get("motor"),
            config=config,
        )
    except NetworkSpecError as exc:
        raise ModelFileError(f"{_locate(source, text, str(exc))}: {exc}") from None


def _coerce_config(table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ValueError("[neural] must be a table")
    names = {f.name for f in dataclasses.fields(NeuralConfig)}
    out = {}
    for key, value in table.items():
        if key not in names:
            raise ValueError(f"unknown neural setting {key!r}")
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def _locate(source: str, text: str, message: str) -> str:
    """The line of the first quoted name in an error message, if the text has it."""
    if "'" in message:
        name = message.split("'")[1]
        return where(source, text, name)
    return source


def load_model(path: str | Path) -> NetworkSpec:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file ({exc.strerror})") from None
    return model_from_dict(parse_toml(text, str(path)), str(path), text)


def model_to_dict(spec: NetworkSpec) -> dict[str, Any]:
    """The inverse of :func:`model_from_dict` (for champions and resolved configs)."""
    neural = {
        f.name: list(v) if isinstance(v := getattr(spec.config, f.name), tuple) else v
        for f in dataclasses.fields(NeuralConfig)
    }
    out = {
        "format_version": FORMAT_VERSION,
        "links": [lk.name for lk in spec.links],
        "agents": {
            a.name: {"e_grid": list(a.e_grid), "i_grid": list(a.i_grid)} for a in spec.agents
        },
        "sensors": {s.name: s.size for s in spec.sensors},
        "neural": neural,
    }
    if spec.motor is not None:  # TOML has no null
        out["motor"] = spec.motor
    return out
