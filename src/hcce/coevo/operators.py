"""The evolutionary step of one species (docs/model.md §6), with preserved IDs.

The best ``1 - replace_fraction`` of the population (by fitness, ties by the secondary score,
then the lower ID) survive unchanged in their slots: the elite. Each freed slot -- taken in
increasing ID order -- receives one offspring, so an offspring takes over the ID of the
individual it replaces and a CG gene pointing at that slot now points at the offspring: no
gene ever dangles. Parents are drawn from the elite by tournament; uniform crossover with
probability ``crossover_prob`` (else a copy of the first parent); then per-gene mutation:
Gaussian (PS, clipped to [0,1]) or a reset to a uniform valid ID (CG).

All random numbers are drawn in fixed shapes, whatever the fitness values, so a step is a
function of (population, ranking, generator) only.
"""

from __future__ import annotations

import numpy as np

from .fitness import ranking
from .spec import Operators


def n_elite(size: int, replace_fraction: float) -> int:
    """Survivors of a population of ``size``: at least one, so there are parents."""
    return max(1, size - int(np.floor(replace_fraction * size + 1e-9)))


def step(
    rng: np.random.Generator,
    population: np.ndarray,
    fitness: np.ndarray,
    secondary: np.ndarray,
    ops: Operators,
    member_sizes: np.ndarray | None = None,
) -> np.ndarray:
    """One generation. ``member_sizes`` (CG only) bounds each gene column's IDs."""
    size, d = population.shape
    order = ranking(fitness, secondary)
    keep = n_elite(size, ops.replace_fraction)
    elite, freed = order[:keep], np.sort(order[keep:])
    n = freed.size
    # Tournament by rank position among the elite: the lowest position drawn wins.
    draws = rng.integers(0, keep, size=(2, n, ops.tournament_size))
    first, second = elite[draws[0].min(axis=1)], elite[draws[1].min(axis=1)]
    cross = rng.random(n) < ops.crossover_prob
    take_second = cross[:, None] & (rng.random((n, d)) < 0.5)
    children = np.where(take_second, population[second], population[first])
    mutate = rng.random((n, d)) < ops.mutation_prob
    if member_sizes is None:
        noise = rng.normal(0.0, ops.mutation_sigma, size=(n, d))
        children = np.clip(np.where(mutate, children + noise, children), 0.0, 1.0)
    else:
        resets = rng.integers(0, member_sizes[None, :], size=(n, d), dtype=np.int64)
        children = np.where(mutate, resets, children)
    out = population.copy()
    out[freed] = children
    return out
