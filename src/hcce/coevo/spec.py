"""The species hierarchy declared as data (model.md §6): species specs, operators, engine config.

A hierarchy is a sequence of :class:`SpeciesSpec`: PS species (real genomes in ``[0,1]^d``)
and CG species (one ID per member species). Local checks (sizes, kinds, seed shapes) happen
here; the structural ones (unknown members, cycles, one top CG) in :mod:`.hierarchy`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errors import HierarchyError, SeedError

Kind = Literal["ps", "cg"]
Frozen = Literal["one", "population"] | None
Coverage = Literal["best", "random", "none"]


@dataclass(frozen=True)
class Operators:
    """The evolutionary step of one species (docs/model.md §6 defaults).

    ``mutation_prob`` is the per-gene probability of Gaussian mutation (PS, sigma
    ``mutation_sigma``, clipped to [0,1]) or of a reset to a random valid ID (CG).
    """

    replace_fraction: float = 0.5
    tournament_size: int = 3
    crossover_prob: float = 0.6
    mutation_prob: float = 0.1
    mutation_sigma: float = 0.1

    def __post_init__(self) -> None:
        for name in ("replace_fraction", "crossover_prob", "mutation_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise HierarchyError(f"operator {name} must be in [0, 1], got {value}")
        if self.tournament_size < 1:
            raise HierarchyError(
                f"operator tournament_size must be >= 1, got {self.tournament_size}"
            )
        if not self.mutation_sigma >= 0.0:
            raise HierarchyError(f"operator mutation_sigma must be >= 0, got {self.mutation_sigma}")


def _task_map(value: Mapping[str, object] | None, what: str, species: str) -> dict | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or not value:
        raise HierarchyError(
            f"species {species!r}: {what} must be a non-empty task -> expression map"
        )
    return dict(value)


@dataclass(frozen=True, eq=False)
class SpeciesSpec:
    """One species of the hierarchy.

    * ``kind="ps"`` needs ``genome_length``; ``kind="cg"`` needs ``members`` (names of PS or
      lower CG species; their order is the order of the genes).
    * ``size``: population size; for ``frozen="one"`` it is 1, for ``frozen="population"`` the
      source's row count (leave it ``None`` or give the same number).
    * ``fitness``: task -> expression (see :mod:`.expr`); ``None`` inherits the CG's above.
    * ``secondary``: task -> expression or list of expressions (lexicographic tie-break).
    * ``frozen``: ``None`` (evolves), ``"one"`` (the source champion, row ``seed_champion`` of
      ``seed_population``, at ID 0) or ``"population"`` (the whole source population).
    * ``seed_population``: initial population (``[size, d]`` floats for PS, ``[size, m]``
      integer IDs for CG); ``seed_members`` names the seed's CG columns when the member list
      grew (genes copied by species name, new members' genes random).
    """

    name: str
    kind: Kind
    size: int | None = None
    genome_length: int | None = None
    members: tuple[str, ...] = ()
    fitness: Mapping[str, str] | None = None
    secondary: Mapping[str, str | Sequence[str]] | None = None
    operators: Operators = field(default_factory=Operators)
    frozen: Frozen = None
    seed_population: np.ndarray | None = None
    seed_members: tuple[str, ...] | None = None
    seed_champion: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.name, str) or not self.name:
            raise HierarchyError(f"species name must be a non-empty string, got {self.name!r}")
        if self.kind not in ("ps", "cg"):
            raise HierarchyError(
                f"species {self.name!r}: kind must be 'ps' or 'cg', got {self.kind!r}"
            )
        if self.frozen not in (None, "one", "population"):
            raise HierarchyError(
                f"species {self.name!r}: frozen must be None, 'one' or 'population', "
                f"got {self.frozen!r}"
            )
        if not isinstance(self.operators, Operators):
            raise HierarchyError(f"species {self.name!r}: operators must be an Operators")
        if isinstance(self.members, str):
            raise HierarchyError(
                f"species {self.name!r}: members must be a sequence of names, not a string"
            )
        set_(self, "members", tuple(self.members))
        set_(self, "fitness", _task_map(self.fitness, "fitness", self.name))
        set_(self, "secondary", _task_map(self.secondary, "secondary", self.name))
        if self.kind == "ps":
            if self.genome_length is not None and isinstance(self.genome_length, np.integer):
                set_(self, "genome_length", int(self.genome_length))
            if self.members:
                raise HierarchyError(f"PS species {self.name!r} cannot have members")
            if (
                isinstance(self.genome_length, bool)
                or not isinstance(self.genome_length, int | np.integer)
                or self.genome_length < 1
            ):
                raise HierarchyError(
                    f"PS species {self.name!r}: genome_length must be an int >= 1, "
                    f"got {self.genome_length!r}"
                )
        else:
            if self.genome_length is not None:
                raise HierarchyError(f"CG species {self.name!r}: genome_length is its member count")
            if not self.members:
                raise HierarchyError(f"CG species {self.name!r} has no members")
            dup = sorted({m for m in self.members if self.members.count(m) > 1})
            if dup:
                raise HierarchyError(f"CG species {self.name!r} lists member {dup[0]!r} twice")
        self._check_seed()
        set_(self, "size", self._effective_size())

    def _effective_size(self) -> int:
        size = self.size
        if size is not None and (not isinstance(size, int | np.integer) or size < 1):
            raise HierarchyError(
                f"species {self.name!r}: population size must be >= 1, got {size!r}"
            )
        if self.frozen == "one":
            if size not in (None, 1):
                raise HierarchyError(f"species {self.name!r}: frozen='one' has size 1, got {size}")
            return 1
        if self.frozen == "population":
            rows = self.seed_population.shape[0]  # type: ignore[union-attr]
            if size not in (None, rows):
                raise SeedError(
                    f"species {self.name!r}: size {size} but its frozen population has {rows} rows"
                )
            return rows
        if size is None:
            raise HierarchyError(f"species {self.name!r}: population size is required")
        if self.seed_population is not None and self.seed_population.shape[0] != size:
            raise SeedError(
                f"species {self.name!r}: seed population has {self.seed_population.shape[0]} "
                f"rows, expected {size}"
            )
        return int(size)

    def _check_seed(self) -> None:
        seed = self.seed_population
        if seed is None:
            if self.frozen is not None:
                raise SeedError(f"frozen species {self.name!r} has no source population")
            if self.seed_members is not None:
                raise SeedError(f"species {self.name!r}: seed_members given without a seed")
            return
        seed = np.array(seed, copy=True)
        object.__setattr__(self, "seed_population", seed)
        if seed.ndim != 2 or seed.shape[0] < 1:
            raise SeedError(
                f"species {self.name!r}: seed population must be a 2-D array with >= 1 row, "
                f"got shape {seed.shape}"
            )
        if self.kind == "ps":
            if self.seed_members is not None:
                raise SeedError(f"PS species {self.name!r} cannot have seed_members")
            if seed.shape[1] != self.genome_length:
                raise SeedError(
                    f"species {self.name!r}: seed genome length {seed.shape[1]} does not match "
                    f"genome_length {self.genome_length}"
                )
            if not np.issubdtype(seed.dtype, np.number) or not np.all(
                np.isfinite(seed) & (seed >= 0.0) & (seed <= 1.0)
            ):
                raise SeedError(f"species {self.name!r}: seed genomes must lie in [0, 1]")
        else:
            cols = self.seed_members if self.seed_members is not None else self.members
            object.__setattr__(self, "seed_members", tuple(cols))
            if seed.shape[1] != len(cols):
                raise SeedError(
                    f"species {self.name!r}: seed has {seed.shape[1]} genes per individual, "
                    f"its seed_members name {len(cols)}"
                )
            if not np.issubdtype(seed.dtype, np.integer):
                raise SeedError(f"CG species {self.name!r}: seed genes must be integer IDs")
        if self.frozen == "one" and not 0 <= self.seed_champion < seed.shape[0]:
            raise SeedError(
                f"species {self.name!r}: seed_champion {self.seed_champion} outside its "
                f"{seed.shape[0]}-row source population"
            )

    @property
    def evolving(self) -> bool:
        return self.frozen is None


def ps(name: str, size: int | None, genome_length: int, **kwargs: object) -> SpeciesSpec:
    """A PS species (shorthand)."""
    return SpeciesSpec(name, "ps", size, genome_length=genome_length, **kwargs)  # type: ignore[arg-type]


def cg(name: str, size: int | None, members: Sequence[str], **kwargs: object) -> SpeciesSpec:
    """A CG species (shorthand)."""
    return SpeciesSpec(name, "cg", size, members=members, **kwargs)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class EngineConfig:
    """Engine-wide settings.

    * ``coverage``: how unused individuals of evolving species are evaluated (docs/model.md §6).
    * ``chunk_size``: if set, ``evaluate`` is called on chunks of exactly this many
      assemblies (the last one padded by repeating its last assembly).
    * ``champion_candidates``/``champion_lifetimes``: champion re-evaluation (docs/model.md §6).
    * ``measures``: optional task -> measure names; if given, expressions are checked
      against it when the engine is built.
    """

    coverage: Coverage = "best"
    chunk_size: int | None = None
    champion_candidates: int = 10
    champion_lifetimes: int = 20
    measures: Mapping[str, Sequence[str]] | None = None

    def __post_init__(self) -> None:
        if self.coverage not in ("best", "random", "none"):
            raise HierarchyError(
                f"coverage must be 'best', 'random' or 'none', got {self.coverage!r}"
            )
        if self.chunk_size is not None and self.chunk_size < 1:
            raise HierarchyError(f"chunk_size must be >= 1, got {self.chunk_size}")
        if self.champion_candidates < 1 or self.champion_lifetimes < 1:
            raise HierarchyError("champion_candidates and champion_lifetimes must be >= 1")
        if self.measures is not None:
            object.__setattr__(
                self, "measures", {t: tuple(names) for t, names in self.measures.items()}
            )
