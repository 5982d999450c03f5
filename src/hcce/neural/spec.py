"""A composite network described as data: agents, sensor arrays, links, the motor agent.

docs/model.md §3.1, §3.4, §3.5. A cortical agent has a predefined E grid and I grid on the unit
square; a sensor array is a source of fixed activations (the sensor readings); a link carries
the excitatory outputs of its source (agent or sensor array) to a target agent's plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hcce.errors import HcceError
from hcce.neural.config import NeuralConfig

CORTICAL_GENOME_LENGTH = 36
DEFAULT_SENSORS = (("distance", 8), ("light", 8), ("reward", 8))


class NetworkSpecError(HcceError):
    """A model description that cannot be built; the message names the offending item."""


def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not name or "->" in name:
        raise NetworkSpecError(f"{what} name must be a non-empty string without '->': {name!r}")


@dataclass(frozen=True)
class AgentSpec:
    """A cortical agent: ``e_grid`` and ``i_grid`` are (columns, rows) of neurons."""

    name: str
    e_grid: tuple[int, int]
    i_grid: tuple[int, int]

    def __post_init__(self) -> None:
        _check_name(self.name, "agent")
        for label, grid in (("E", self.e_grid), ("I", self.i_grid)):
            if len(grid) != 2 or any(int(n) != n or n < 1 for n in grid):
                raise NetworkSpecError(
                    f"agent {self.name!r}: {label} grid must be two integers >= 1, got {grid}"
                )

    @property
    def n_e(self) -> int:
        return self.e_grid[0] * self.e_grid[1]

    @property
    def n_i(self) -> int:
        return self.i_grid[0] * self.i_grid[1]


@dataclass(frozen=True)
class SensorSpec:
    """A sensor array: ``size`` readings in [0, 1] that act as excitatory outputs."""

    name: str
    size: int = 8

    def __post_init__(self) -> None:
        _check_name(self.name, "sensor array")
        if int(self.size) != self.size or self.size < 1:
            raise NetworkSpecError(f"sensor array {self.name!r}: size must be >= 1")


DEFAULT_SENSOR_SPECS = tuple(SensorSpec(name, size) for name, size in DEFAULT_SENSORS)


@dataclass(frozen=True)
class LinkSpec:
    """A link agent from ``source`` (agent or sensor array) to ``target`` (an agent)."""

    source: str
    target: str

    @property
    def name(self) -> str:
        return f"{self.source}->{self.target}"


@dataclass(frozen=True)
class NetworkSpec:
    """The whole composite model. Sensor order is the order of the sensor input vector."""

    agents: tuple[AgentSpec, ...]
    links: tuple[LinkSpec, ...]
    sensors: tuple[SensorSpec, ...] = DEFAULT_SENSOR_SPECS
    motor: str | None = None
    config: NeuralConfig = field(default_factory=NeuralConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "agents", tuple(self.agents))
        object.__setattr__(self, "links", tuple(self.links))
        object.__setattr__(self, "sensors", tuple(self.sensors))
        if not self.agents:
            raise NetworkSpecError("a network needs at least one agent")
        names = [a.name for a in self.agents] + [s.name for s in self.sensors]
        for name in names:
            if names.count(name) > 1:
                raise NetworkSpecError(f"name {name!r} is used twice (agents and sensor arrays)")
        agents = {a.name for a in self.agents}
        seen = set()
        for link in self.links:
            if link.source not in names:
                raise NetworkSpecError(f"link {link.name!r}: unknown source {link.source!r}")
            if link.target not in agents:
                what = "a sensor array" if link.target in names else "unknown"
                raise NetworkSpecError(
                    f"link {link.name!r}: target {link.target!r} is {what}; a link ends on an agent"
                )
            if link.name in seen:
                raise NetworkSpecError(f"link {link.name!r} is declared twice")
            seen.add(link.name)
        if self.motor is not None and self.motor not in agents:
            raise NetworkSpecError(f"motor agent {self.motor!r} is not an agent of the network")

    def agent(self, name: str) -> AgentSpec:
        for a in self.agents:
            if a.name == name:
                return a
        raise NetworkSpecError(f"unknown agent {name!r}")

    def source_size(self, name: str) -> int:
        """Number of excitatory outputs of a link source (agent E neurons or sensor readings)."""
        for a in self.agents:
            if a.name == name:
                return a.n_e
        for s in self.sensors:
            if s.name == name:
                return s.size
        raise NetworkSpecError(f"unknown link source {name!r}")

    def links_onto(self, target: str) -> tuple[LinkSpec, ...]:
        return tuple(link for link in self.links if link.target == target)

    @property
    def n_sensor_inputs(self) -> int:
        return sum(s.size for s in self.sensors)

    def genome_lengths(self) -> dict[str, int]:
        """Genome length of every agent (36) and every link (2 per source neuron), by name."""
        lengths = {a.name: CORTICAL_GENOME_LENGTH for a in self.agents}
        lengths.update({lk.name: 2 * self.source_size(lk.source) for lk in self.links})
        return lengths

    @property
    def n_synapses(self) -> int:
        """Dense synapse count (all potential synapses of all six sets of every agent)."""
        total = 0
        for a in self.agents:
            n_aff = sum(self.source_size(lk.source) for lk in self.links_onto(a.name))
            total += (a.n_e + a.n_i) * (n_aff + a.n_e + a.n_i)
        return total
