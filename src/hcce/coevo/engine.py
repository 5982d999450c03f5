"""The epoch of HCCE (docs/model.md §6) as ``ask`` (what to evaluate) and ``tell`` (measures in,
fitness and next state out): vary, assemble, evaluate, assign fitness, log.

One epoch ``e`` (``state.epoch == e`` before it):

1. ``ask``: if ``e > 0``, every evolving species takes one evolutionary step from the fitness
   of epoch ``e - 1`` (operators stream of epoch ``e``; :mod:`.operators`); every top-CG
   individual resolves to an assembly, plus coverage (:mod:`.assembly`); the assemblies of
   distinct genomes are the batch to evaluate, all with the epoch's evaluation key (common
   random numbers), optionally in fixed-size chunks;
2. whoever drives the loop evaluates them (:func:`evaluate_batch`, or a distributed backend);
3. ``tell``: eq. (2) then eq. (1) give each individual its fitness (:mod:`.fitness`); the best
   assembly (by the top species' expression) is kept for next epoch's coverage, and
   per-species statistics are returned.

So the returned state holds each population together with its own fitness. :func:`epoch` is
the three in one call; the loop over epochs, with persistence, belongs to the caller
(:mod:`hcce.experiments.loop`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import jax
import numpy as np

from . import assembly, keys
from .errors import EvaluationError
from .expr import FitnessFn
from .fitness import assign, ranking, top_scores
from .hierarchy import Hierarchy, build_hierarchy
from .operators import step
from .spec import EngineConfig, SpeciesSpec
from .state import EcoState, initial_state

Batch = dict[str, np.ndarray]
MeasureTable = dict[str, dict[str, np.ndarray]]
Evaluate = Callable[[Batch, jax.Array], Mapping[str, Mapping[str, np.ndarray]]]
Distinct = Callable[[Batch], tuple[np.ndarray, np.ndarray]]  # batch -> (keep, expand)


@dataclass(frozen=True, eq=False)
class Engine:
    """A compiled hierarchy plus the engine's config: the static part of a run."""

    hierarchy: Hierarchy
    config: EngineConfig

    @property
    def names(self) -> tuple[str, ...]:
        return self.hierarchy.names


def make_engine(
    species: Sequence[SpeciesSpec],
    config: EngineConfig | None = None,
    functions: Mapping[str, FitnessFn] | None = None,
) -> Engine:
    """Validate the hierarchy and compile its fitness expressions.

    ``functions`` adds ``"@name"`` fitness callables to the process-wide registry's.
    """
    config = config or EngineConfig()
    return Engine(build_hierarchy(species, functions, config.measures), config)


def init(engine: Engine, seed: int) -> EcoState:
    """The ecosystem before its first epoch (random, seeded and frozen populations)."""
    return initial_state(engine.hierarchy, seed)


def _check_measures(out: object, size: int) -> MeasureTable:
    if not isinstance(out, Mapping):
        raise EvaluationError(f"evaluate must return task -> measure -> array, got {type(out)}")
    table: MeasureTable = {}
    for task, measures in out.items():
        if not isinstance(measures, Mapping):
            raise EvaluationError(f"evaluate: task {task!r} is not a measure -> array map")
        table[task] = {}
        for name, values in measures.items():
            arr = np.asarray(values, dtype=np.float64)
            if arr.shape != (size,):
                raise EvaluationError(
                    f"evaluate: task {task!r}, measure {name!r} has shape {arr.shape}, "
                    f"expected ({size},)"
                )
            table[task][name] = arr
    return table


def batch_chunks(batch: Batch, chunk_size: int, count: int | None = None) -> list[Batch]:
    """The first ``count`` (default all) chunks of exactly ``chunk_size`` assemblies that
    :func:`evaluate_batch` evaluates, the last padded by repeating the last assembly."""
    size = len(next(iter(batch.values())))
    starts = range(0, size, chunk_size)[:count]
    pick = lambda s: np.minimum(np.arange(s, s + chunk_size), size - 1)  # noqa: E731
    return [{n: g[pick(start)] for n, g in batch.items()} for start in starts]


def evaluate_batch(
    evaluate: Evaluate, batch: Batch, key: jax.Array, chunk_size: int | None
) -> MeasureTable:
    """``evaluate`` on ``batch`` (``K`` assemblies), in chunks of exactly ``chunk_size``
    (the last padded by repeating the last assembly) all with the same ``key``.

    An ``evaluate`` with a ``map(chunks, key) -> [measures, ...]`` method gets all the chunks
    at once (a distributed backend evaluates them in parallel); otherwise one call per chunk.
    """
    size = len(next(iter(batch.values())))
    if chunk_size is None:
        return _check_measures(evaluate(batch, key), size)
    starts = range(0, size, chunk_size)
    chunks = batch_chunks(batch, chunk_size)
    mapped = getattr(evaluate, "map", None)
    outs = mapped(chunks, key) if callable(mapped) else (evaluate(c, key) for c in chunks)
    parts = []
    for start, raw in zip(starts, outs, strict=True):
        out = _check_measures(raw, chunk_size)
        keep = min(chunk_size, size - start)
        parts.append({t: {m: v[:keep] for m, v in ms.items()} for t, ms in out.items()})
    return {
        t: {m: np.concatenate([p[t][m] for p in parts]) for m in ms} for t, ms in parts[0].items()
    }


def _diversity(pop: np.ndarray, is_ps: bool) -> float:
    """docs/model.md §6: mean over genes of the population's std (PS) / of distinct IDs (CG)."""
    if is_ps:
        return float(np.mean(np.std(pop, axis=0)))
    s = np.sort(pop, axis=0)
    return float(np.mean(1 + np.count_nonzero(s[1:] != s[:-1], axis=0)))


def _summary(f: np.ndarray) -> dict[str, float]:
    return {"best": float(np.max(f)), "mean": float(np.mean(f)), "median": float(np.median(f))}


def species_stats(
    h: Hierarchy,
    pops: Sequence[np.ndarray],
    fitness: Sequence[np.ndarray],
    per_task: Sequence[np.ndarray] | None = None,
) -> dict:
    """Per species: best/mean/median fitness (eq. 1), diversity, distinct IDs the level above
    uses; with ``per_task``, also best/mean/median of each task's ``f_{s,t}`` (eq. 2)."""
    out = {}
    for s, spec in enumerate(h.specs):
        p = h.parent[s]
        used = None if p < 0 else int(np.unique(pops[p][:, h.parent_col[s]]).size)
        out[spec.name] = {
            **_summary(fitness[s]),
            "diversity": _diversity(pops[s], spec.kind == "ps"),
            "used_ids": used,
        }
        if per_task is not None:
            tasks = [task for task, _ in h.fitness[s]]
            out[spec.name]["tasks"] = {
                task: _summary(per_task[s][:, j]) for j, task in enumerate(tasks)
            }
    return out


@dataclass(frozen=True, eq=False)
class Asked:
    """What epoch ``epoch`` asks to have evaluated: the populations after variation, their
    assemblies, the assemblies of distinct genomes as one batch (member -> genomes), and the
    key and chunk size to evaluate them with. ``expand[k]`` is the batch row of distinct
    assembly ``k`` (``assemblies.unique[k]``): assemblies of distinct IDs whose genomes are
    all identical share one row (:func:`~hcce.coevo.assembly.distinct_genomes`), and so do
    those ``ask``'s ``distinct`` merged."""

    epoch: int
    populations: list[np.ndarray]
    assemblies: assembly.Assemblies
    batch: Batch
    expand: np.ndarray
    key: jax.Array
    chunk_size: int | None

    @property
    def size(self) -> int:
        """Assemblies to evaluate: rows of ``batch``."""
        return len(next(iter(self.batch.values())))


def ask(engine: Engine, state: EcoState, distinct: Distinct | None = None) -> Asked:
    """Vary and assemble epoch ``state.epoch``: what :func:`tell` needs measures of.

    Assemblies of identical genomes are one row of the batch; ``distinct(batch) -> (keep,
    expand)`` (:func:`~hcce.coevo.assembly.distinct_rows`' contract), where given, merges
    the rows its evaluator would give the same measures (e.g. distinct genomes that decode
    to one network)."""
    h, cfg, e, seed = engine.hierarchy, engine.config, state.epoch, state.seed
    pops = [np.asarray(state.populations[n]) for n in h.names]
    if e > 0:
        words = keys.stream_words(seed, e, keys.STREAM_OPERATORS)
        for s, spec in enumerate(h.specs):
            if not h.evolving[s]:
                continue
            member_sizes = None if spec.kind == "ps" else h.sizes[list(h.members[s])]
            pops[s] = step(
                keys.branch_rng(words, int(h.stream_ids[s])),
                pops[s],
                state.fitness[spec.name],
                state.secondary[spec.name],
                spec.operators,
                member_sizes,
            )
    cov_words = keys.stream_words(seed, e, keys.STREAM_COVERAGE) if cfg.coverage != "none" else ()
    best_prev = state.best_assembly if np.all(state.best_assembly >= 0) else None
    asm = assembly.build(h, pops, cfg.coverage, best_prev, cov_words)
    genomes = assembly.batch(h, pops, asm.unique)
    keep, expand = assembly.distinct_genomes(genomes)
    if distinct is not None:
        keep_more, expand_more = distinct({name: g[keep] for name, g in genomes.items()})
        keep, expand = keep[keep_more], expand_more[expand]
    return Asked(
        epoch=e,
        populations=pops,
        assemblies=asm,
        batch={name: g[keep] for name, g in genomes.items()},
        expand=expand,
        key=keys.evaluation_key(seed, e),
        chunk_size=cfg.chunk_size,
    )


def tell(
    engine: Engine, state: EcoState, asked: Asked, measures: Mapping[str, Mapping[str, object]]
) -> tuple[EcoState, dict]:
    """The measures of ``asked.batch`` (task -> measure -> one value per row) in; the next
    state and the epoch's log (plain, JSON-able) out. The log's ``n_evaluations`` counts the
    distinct assemblies (by IDs: the method's count, comparable across versions and with
    other methods), ``n_evaluated`` the rows of the batch actually evaluated."""
    h, seed, e = engine.hierarchy, state.seed, state.epoch
    if asked.epoch != e:
        raise EvaluationError(f"tell: asked for epoch {asked.epoch}, the state is at epoch {e}")
    pops, asm = asked.populations, asked.assemblies
    measures = _check_measures(measures, asked.size)
    measures = {t: {m: v[asked.expand] for m, v in ms.items()} for t, ms in measures.items()}
    per_task: list[np.ndarray] = []
    fitness, secondary = assign(h, asm, measures, per_task)

    score, sec = top_scores(h, measures, asm.n_unique)
    row = int(ranking(score[asm.inverse], sec[asm.inverse])[0])
    k = int(asm.inverse[row])
    new = EcoState(
        seed=seed,
        epoch=e + 1,
        populations=dict(zip(h.names, pops, strict=True)),
        fitness=dict(zip(h.names, fitness, strict=True)),
        secondary=dict(zip(h.names, secondary, strict=True)),
        best_assembly=asm.ids[row],
        best_score=float(score[k]),
    )
    log = {
        "epoch": e,
        "n_assemblies": asm.n_top,
        "n_coverage": asm.n_rows - asm.n_top,
        "n_evaluations": asm.n_unique,  # the method's count: distinct assemblies
        "n_evaluated": asked.size,  # rollouts run: one per distinct network
        "best_score": float(score[k]),
        "best_assembly": {n: int(i) for n, i in zip(h.names, asm.ids[row], strict=True)},
        "best_measures": {t: {m: float(v[k]) for m, v in ms.items()} for t, ms in measures.items()},
        "species": species_stats(h, pops, fitness, per_task),
    }
    return new, log


def epoch(engine: Engine, state: EcoState, evaluate: Evaluate) -> tuple[EcoState, dict]:
    """One epoch in one call: :func:`ask`, :func:`evaluate_batch`, :func:`tell`."""
    asked = ask(engine, state)
    measures = evaluate_batch(evaluate, asked.batch, asked.key, asked.chunk_size)
    return tell(engine, state, asked, measures)
