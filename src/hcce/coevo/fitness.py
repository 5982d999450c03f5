"""Fitness assignment, eq. (1)-(2) of the paper (docs/model.md §6), and the ranking it induces.

For species s, task t and a membership k (an assembly row crediting the individual):
``f^k_{s,t}`` = the species' expression for task t on that assembly's measures; then

* eq. (2): ``f_{s,t} = max_k f^k_{s,t}`` over the individual's memberships;
* eq. (1): ``f_s = prod_t f_{s,t}``;

in that order (``prod_t max_k``), 0 for an individual in no assembly. A secondary score (a
list of components, each its own task -> expression map) is assigned by the same max/product
rule and only breaks ties in ``f_s`` (lexicographically, then the lower ID); an individual in
no assembly gets ``-inf`` there, so it ranks below every member. Only ``f_s`` is logged.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .assembly import Assemblies
from .errors import EvaluationError
from .hierarchy import Hierarchy, TaskProgram

MeasureTable = Mapping[str, Mapping[str, np.ndarray]]


def max_per_task(ids: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """eq. (2): ``f_{s,t} = max_k f^k_{s,t}`` per individual and task, ``[n, T]`` (0 for an
    individual in no assembly), and which individuals were members."""
    values = np.asarray(values, dtype=np.float64).reshape(len(ids), -1)
    best = np.full((n, values.shape[1]), -np.inf)
    np.maximum.at(best, np.asarray(ids, dtype=np.int64), values)
    member = np.zeros(n, dtype=bool)
    member[ids] = True
    return np.where(member[:, None], best, 0.0), member


def max_prod(ids: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """eq. (2) then eq. (1): ``ids [M]`` individuals, ``values [M, T]`` their ``f^k_{s,t}``.

    Returns ``(prod_t max_k values, member)`` over ``n`` individuals; a non-member gets 0.
    """
    per_task, member = max_per_task(ids, values, n)
    return np.where(member, np.prod(per_task, axis=1), 0.0), member  # eq. (1)


def program_values(
    program: TaskProgram, measures: MeasureTable, size: int, species: str, cache: dict
) -> np.ndarray:
    """``f^k_{s,t}`` for every distinct assembly k: ``[K, T]``."""
    cols = []
    for task, expr in program:
        key = (task, expr.text)
        if key not in cache:
            if task not in measures:
                raise EvaluationError(
                    f"species {species!r}: the evaluator returned no task {task!r} "
                    f"(tasks: {', '.join(sorted(measures)) or 'none'})"
                )
            values = expr(measures[task], size)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise EvaluationError(
                    f"species {species!r}, task {task!r}: expression {expr.text!r} is "
                    f"non-finite ({values[bad[0]]}) for assembly {bad[0]}"
                )
            cache[key] = values
        cols.append(cache[key])
    return np.stack(cols, axis=1)


def assign(
    h: Hierarchy, asm: Assemblies, measures: MeasureTable, per_task: list | None = None
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per species (preorder): fitness ``[N_s]`` and secondary scores ``[N_s, C_s]``; with a
    ``per_task`` list, also appends each species' ``f_{s,t}`` ``[N_s, T]`` (eq. 2) to it."""
    cache: dict = {}
    K = asm.n_unique
    fitness, secondary = [], []
    for s, spec in enumerate(h.specs):
        rows = np.flatnonzero(h.in_subtree[asm.root, s])
        ids, k = asm.ids[rows, s], asm.inverse[rows]
        n = int(h.sizes[s])
        tasks, member = max_per_task(
            ids, program_values(h.fitness[s], measures, K, spec.name, cache)[k], n
        )
        f = np.where(member, np.prod(tasks, axis=1), 0.0)  # eq. (1)
        if per_task is not None:
            per_task.append(tasks)
        sec = np.zeros((n, len(h.secondary[s])))
        for j, comp in enumerate(h.secondary[s]):
            vals = program_values(comp, measures, K, spec.name, cache)[k]
            sec[:, j] = np.where(member, max_prod(ids, vals, n)[0], -np.inf)
        fitness.append(f)
        secondary.append(sec)
    return fitness, secondary


def ranking(fitness: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Indices best first: by fitness, then secondary components in order, then lower ID."""
    n = len(fitness)
    keys = [np.arange(n)]  # lexsort's last key is the primary one
    keys += [-secondary[:, j] for j in range(secondary.shape[1] - 1, -1, -1)]
    keys.append(-np.asarray(fitness))
    return np.lexsort(keys)


def top_scores(h: Hierarchy, measures: MeasureTable, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The top species' eq. (1) score of single assemblies (product over tasks of its
    expression; one membership, so no max) and its secondary components: ``[K]``, ``[K, C]``."""
    name = h.specs[h.top].name
    cache: dict = {}
    score = np.prod(program_values(h.fitness[h.top], measures, size, name, cache), axis=1)
    sec = np.zeros((size, len(h.secondary[h.top])))
    for j, comp in enumerate(h.secondary[h.top]):
        sec[:, j] = np.prod(program_values(comp, measures, size, name, cache), axis=1)
    return score, sec
