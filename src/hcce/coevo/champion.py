"""Champion selection (docs/model.md §6): not one lucky draw.

The candidates are the distinct assemblies of the best-ranked top-CG individuals of the last
evaluated epoch (ranked by their fitness, then secondary score, then ID; the first
``champion_candidates`` distinct PS tuples). Each is re-evaluated on ``champion_lifetimes``
fresh lifetimes: one ``evaluate`` call (chunked like an epoch) per lifetime ``l`` with the
key ``champion_key(seed, l)`` -- a branch of the key tree that no epoch uses -- and ranked by
the top species' eq. (1) score of its own fitness expression averaged over the lifetimes
(ties: the better-ranked candidate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import assembly, keys
from .engine import Engine, Evaluate, evaluate_batch
from .errors import CoevoError
from .fitness import ranking, top_scores
from .state import EcoState


@dataclass(frozen=True, eq=False)
class Champion:
    """The chosen assembly: one ID and one genome per species (CG genomes are the ID
    genes), its mean score and the per-lifetime and per-candidate scores behind it."""

    ids: dict[str, int]
    genomes: dict[str, np.ndarray]
    score: float
    lifetime_scores: np.ndarray  # [L] the champion's score per lifetime
    candidate_ids: np.ndarray  # [C, S] every candidate's IDs (hierarchy preorder)
    candidate_scores: np.ndarray  # [C] mean score per candidate


def candidates(engine: Engine, state: EcoState, n: int) -> np.ndarray:
    """Rows ``[C, S]`` of the best distinct top-level assemblies of ``state``."""
    h = engine.hierarchy
    top = h.names[h.top]
    order = ranking(state.fitness[top], state.secondary[top])
    pops = [np.asarray(state.populations[name]) for name in h.names]
    rows = assembly.resolve(h, pops, h.top, order)
    _, first = np.unique(rows[:, h.ps], axis=0, return_index=True)
    return rows[np.sort(first)[:n]]


def select_champion(
    engine: Engine,
    state: EcoState,
    evaluate: Evaluate,
    n_candidates: int | None = None,
    n_lifetimes: int | None = None,
) -> Champion:
    """Re-evaluate the top assemblies on fresh lifetimes and pick the best on average."""
    if state.epoch < 1:
        raise CoevoError("select_champion needs an evaluated state (run at least one epoch)")
    h, cfg = engine.hierarchy, engine.config
    n_candidates = n_candidates or cfg.champion_candidates
    n_lifetimes = n_lifetimes or cfg.champion_lifetimes
    rows = candidates(engine, state, n_candidates)
    pops = [np.asarray(state.populations[name]) for name in h.names]
    batch = assembly.batch(h, pops, rows[:, h.ps])
    scores = np.empty((n_lifetimes, len(rows)))
    for lifetime in range(n_lifetimes):
        key = keys.champion_key(state.seed, lifetime)
        measures = evaluate_batch(evaluate, batch, key, cfg.chunk_size)
        scores[lifetime] = top_scores(h, measures, len(rows))[0]
    mean = scores.mean(axis=0)
    best = int(np.argmax(mean))
    ids = rows[best]
    return Champion(
        ids={name: int(i) for name, i in zip(h.names, ids, strict=True)},
        genomes={name: pops[s][ids[s]].copy() for s, name in enumerate(h.names)},
        score=float(mean[best]),
        lifetime_scores=scores[:, best].copy(),
        candidate_ids=rows,
        candidate_scores=mean,
    )
