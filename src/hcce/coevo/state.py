"""The ecosystem state (docs/model.md §6, §8): data only, so the run store can checkpoint it.

:class:`EcoState` holds every population (PS: float64 ``[N, d]``; CG: int64 ``[N, m]``), the
fitness and secondary scores of the last evaluation, the last epoch's best assembly and the
epoch counter. The RNG state *is* ``(seed, epoch)``: every key is derived from them
(:mod:`.keys`), so nothing else is needed to continue a run exactly.

:func:`to_data` / :func:`from_data` turn it into ``(arrays, meta)`` -- a dict of numpy arrays
for ``.npz`` and a JSON-able dict -- and back, checking it against the engine's hierarchy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import __version__
from .errors import CheckpointError, SeedError
from .hierarchy import Hierarchy
from .keys import branch_rng, check_seed, init_words

FORMAT = "hcce.coevo.ecosystem"
FORMAT_VERSION = 1


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class EcoState:
    """All of an ecosystem at the end of an epoch (``epoch`` = epochs evaluated so far).

    Dicts are keyed by species name in the hierarchy's preorder. Arrays are read-only.
    ``best_assembly`` is -1 everywhere (and ``best_score`` NaN) before the first epoch.
    """

    seed: int
    epoch: int
    populations: dict[str, np.ndarray]
    fitness: dict[str, np.ndarray]
    secondary: dict[str, np.ndarray]
    best_assembly: np.ndarray
    best_score: float

    def __post_init__(self) -> None:
        for table in ("populations", "fitness", "secondary"):
            frozen = {name: _frozen(a) for name, a in getattr(self, table).items()}
            object.__setattr__(self, table, frozen)
        object.__setattr__(self, "best_assembly", _frozen(self.best_assembly))


def seed_cg_genes(h: Hierarchy, s: int, seed: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A CG seed mapped onto the CG's current members (docs/model.md §6): genes of members the
    seed knew are copied by species name, new members' genes drawn at random. A gene into
    a population of one (e.g. a frozen champion) can only be 0 and becomes 0."""
    spec = h.specs[s]
    cols = spec.seed_members or spec.members
    out = np.empty((seed.shape[0], len(spec.members)), dtype=np.int64)
    for j, m in enumerate(h.members[s]):
        name, n = h.specs[m].name, int(h.sizes[m])
        if name not in cols:
            out[:, j] = rng.integers(0, n, size=seed.shape[0])
            continue
        genes = np.asarray(seed[:, cols.index(name)], dtype=np.int64)
        if n == 1:
            genes = np.zeros_like(genes)
        bad = np.flatnonzero((genes < 0) | (genes >= n))
        if bad.size:
            raise SeedError(
                f"species {spec.name!r}: seed gene for member {name!r} holds ID "
                f"{genes[bad[0]]}, outside its population of {n}"
            )
        out[:, j] = genes
    return out


def initial_population(h: Hierarchy, s: int, seed: int) -> np.ndarray:
    """Species ``s``'s first population: random, seeded, or its frozen source."""
    spec = h.specs[s]
    rng = branch_rng(init_words(seed), int(h.stream_ids[s]))
    n = int(h.sizes[s])
    source = spec.seed_population
    if source is not None:
        if spec.frozen == "one":
            source = source[spec.seed_champion : spec.seed_champion + 1]
        if spec.kind == "ps":
            return np.asarray(source, dtype=np.float64).copy()
        return seed_cg_genes(h, s, source, rng)
    if spec.kind == "ps":
        return rng.random((n, spec.genome_length))  # type: ignore[arg-type]
    highs = h.sizes[list(h.members[s])]
    return rng.integers(0, highs[None, :], size=(n, len(highs)), dtype=np.int64)


def initial_state(h: Hierarchy, seed: int) -> EcoState:
    seed = check_seed(seed)
    pops = {spec.name: initial_population(h, s, seed) for s, spec in enumerate(h.specs)}
    return EcoState(
        seed=seed,
        epoch=0,
        populations=pops,
        fitness={n: np.zeros(len(p)) for n, p in pops.items()},
        secondary={
            spec.name: np.zeros((int(h.sizes[s]), len(h.secondary[s])))
            for s, spec in enumerate(h.specs)
        },
        best_assembly=np.full(len(h.specs), -1, dtype=np.int64),
        best_score=float("nan"),
    )


def _species_meta(h: Hierarchy) -> list[dict]:
    return [
        {
            "name": s.name,
            "kind": s.kind,
            "size": int(s.size),  # type: ignore[arg-type]
            "genome_length": s.genome_length,
            "members": list(s.members),
            "frozen": s.frozen,
        }
        for s in h.specs
    ]


def to_data(h: Hierarchy, state: EcoState) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)``: arrays for ``np.savez``, meta for ``json.dump``."""
    arrays: dict[str, np.ndarray] = {}
    for name in h.names:
        arrays[f"population/{name}"] = np.array(state.populations[name])
        arrays[f"fitness/{name}"] = np.array(state.fitness[name])
        arrays[f"secondary/{name}"] = np.array(state.secondary[name])
    arrays["best_assembly"] = np.array(state.best_assembly)
    arrays["best_score"] = np.array(state.best_score, dtype=np.float64)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "hcce_version": __version__,
        "key_impl": "threefry2x32",
        "seed": state.seed,
        "epoch": state.epoch,
        "species": _species_meta(h),
    }
    return arrays, meta


def from_data(h: Hierarchy, arrays: Mapping[str, np.ndarray], meta: Mapping) -> EcoState:
    """Rebuild a state saved by :func:`to_data`, checking it fits ``h``."""
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint format {meta.get('format')!r} v{meta.get('format_version')!r}, "
            f"expected {FORMAT!r} v{FORMAT_VERSION}"
        )
    saved = {d["name"]: d for d in meta.get("species", [])}
    for want in _species_meta(h):
        got = saved.get(want["name"])
        if got is None:
            raise CheckpointError(f"checkpoint has no species {want['name']!r}")
        for k, v in want.items():
            if got.get(k) != v:
                raise CheckpointError(
                    f"checkpoint species {want['name']!r}: {k} is {got.get(k)!r}, engine has {v!r}"
                )
    extra = sorted(set(saved) - set(h.names))
    if extra:
        raise CheckpointError(f"checkpoint has species {extra[0]!r} the engine does not know")

    def get(key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        if key not in arrays:
            raise CheckpointError(f"checkpoint lacks array {key!r}")
        a = np.asarray(arrays[key])
        if shape is not None and a.shape != shape:
            raise CheckpointError(f"checkpoint array {key!r} has shape {a.shape}, expected {shape}")
        return a

    seed = check_seed(int(meta["seed"]))
    pops, fit, sec = {}, {}, {}
    for s, spec in enumerate(h.specs):
        name, n = spec.name, int(h.sizes[s])
        pop = get(f"population/{name}")
        width = spec.genome_length if spec.kind == "ps" else len(spec.members)
        if pop.shape != (n, width):
            raise CheckpointError(
                f"checkpoint population {name!r} has shape {pop.shape}, expected {(n, width)}"
            )
        if spec.kind == "cg":
            for j, m in enumerate(h.members[s]):
                bad = np.flatnonzero((pop[:, j] < 0) | (pop[:, j] >= h.sizes[m]))
                if bad.size:
                    raise CheckpointError(
                        f"checkpoint CG {name!r}, individual {bad[0]}: gene for member "
                        f"{h.specs[m].name!r} holds ID {pop[bad[0], j]}, "
                        f"outside 0..{h.sizes[m] - 1}"
                    )
            pop = pop.astype(np.int64)
        elif not np.all((pop >= 0.0) & (pop <= 1.0)):
            raise CheckpointError(f"checkpoint population {name!r} has genes outside [0, 1]")
        if not spec.evolving and not np.array_equal(pop, initial_population(h, s, seed)):
            raise CheckpointError(f"checkpoint's frozen species {name!r} differs from its source")
        pops[name] = pop
        fit[name] = get(f"fitness/{name}", (n,)).astype(np.float64)
        sec[name] = get(f"secondary/{name}", (n, len(h.secondary[s]))).astype(np.float64)
    best = get("best_assembly", (len(h.specs),)).astype(np.int64)
    if not (np.all(best == -1) or np.all((best >= 0) & (best < h.sizes))):
        bad = int(np.flatnonzero((best < 0) | (best >= h.sizes))[0])
        raise CheckpointError(
            f"checkpoint best assembly: ID {best[bad]} of species {h.names[bad]!r} "
            f"outside 0..{h.sizes[bad] - 1}"
        )
    return EcoState(
        seed=seed,
        epoch=int(meta["epoch"]),
        populations=pops,
        fitness=fit,
        secondary=sec,
        best_assembly=best,
        best_score=float(get("best_score")),
    )
