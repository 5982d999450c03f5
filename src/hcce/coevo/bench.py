"""Benchmarks of the engine (docs/model.md §2: benchmarks are code): paper-scale speed, DEAP.

* :func:`bookkeeping` -- one epoch of the engine's own work at paper scale (9 PS species of
  200, three CGs of 300, a top CG of 400; docs/model.md §7) with a trivial evaluator: assembly
  resolution, coverage, de-duplication, fitness assignment, every evolutionary step. The
  evaluator's own time is measured and subtracted. Target: under 0.5 s on 2 cores.
* :func:`compare_with_deap` -- hcce against DEAP's cooperative coevolution (Potter & De
  Jong, as in DEAP's ``coop`` examples) on the same decomposable problem
  (:mod:`.toys`) at the same evaluation budget, over several seeds: best score reached and
  evaluations needed to come within 1e-3 of the optimum. DEAP is imported lazily.

``run(quick, console)`` prints both (``hcce bench coevo`` once the CLI registers it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import engine as eng
from .spec import EngineConfig, SpeciesSpec, cg, ps
from .toys import separable_evaluator, separable_targets, trivial_evaluator


def paper_scale_species(scale: float = 1.0, genome_length: int = 36) -> list[SpeciesSpec]:
    """top{CG1{P0..P2}, CG2{P3..P5}, CG3{P6..P8}} at docs/model.md §7's sizes times ``scale``."""

    def n(x: int) -> int:
        return max(2, round(x * scale))

    names = [f"P{i}" for i in range(9)]
    specs = [
        cg(
            "top",
            n(400),
            ["CG1", "CG2", "CG3"],
            fitness={"task": "score"},
            secondary={"task": ["max(score, 1e-3)", "score"]},
        )
    ]
    specs += [cg(f"CG{j + 1}", n(300), names[3 * j : 3 * j + 3]) for j in range(3)]
    specs += [ps(p, n(200), genome_length) for p in names]
    return specs


@dataclass(frozen=True)
class Bookkeeping:
    epoch_s: float  # mean wall time of an epoch, evaluator included
    evaluator_s: float  # of which in the evaluator
    evaluations: float  # mean distinct assemblies per epoch

    @property
    def bookkeeping_s(self) -> float:
        return self.epoch_s - self.evaluator_s


def bookkeeping(scale: float = 1.0, epochs: int = 5, seed: int = 0) -> Bookkeeping:
    """Time ``epochs`` epochs (after one warm-up epoch) with a trivial evaluator."""
    engine = eng.make_engine(paper_scale_species(scale))
    inner = trivial_evaluator()
    spent = [0.0]

    def evaluate(batch, key):
        start = time.perf_counter()
        out = inner(batch, key)
        spent[0] += time.perf_counter() - start
        return out

    state, _ = eng.epoch(engine, eng.init(engine, seed), evaluate)
    spent[0] = 0.0
    evals = 0
    start = time.perf_counter()
    for _ in range(epochs):
        state, log = eng.epoch(engine, state, evaluate)
        evals += log["n_evaluations"]
    total = time.perf_counter() - start
    return Bookkeeping(total / epochs, spent[0] / epochs, evals / epochs)


DIMS = {"A": 4, "B": 4, "C": 4}


def _hcce_species(size: int) -> list[SpeciesSpec]:
    return [
        cg("top", size, ["G1", "G2"], fitness={"task": "score"}),
        cg("G1", size, ["A", "B"]),
        cg("G2", size, ["C"]),
        *(ps(name, size, d) for name, d in DIMS.items()),
    ]


def hcce_curve(seed: int, budget: int, size: int = 30) -> list[tuple[int, float]]:
    """(evaluations so far, best score so far) after each epoch, until ``budget``."""
    engine = eng.make_engine(_hcce_species(size), EngineConfig(coverage="best"))
    evaluate = separable_evaluator(separable_targets(DIMS, seed))
    state, used, best, curve = eng.init(engine, seed), 0, -np.inf, []
    while used < budget:
        state, log = eng.epoch(engine, state, evaluate)
        used += log["n_evaluations"]
        best = max(best, log["best_score"])
        curve.append((used, best))
    return curve


def deap_curve(seed: int, budget: int, size: int = 30) -> list[tuple[int, float]]:
    """Potter & De Jong cooperative coevolution with DEAP (``deap/examples/coev/coop_*``):
    one species per PS block, each individual evaluated with the best representative of the
    other species; the same operators as hcce's defaults (tournament 3, uniform crossover
    0.6, Gaussian sigma 0.1 per gene p 0.1 clipped to [0,1])."""
    import random

    from deap import base, creator, tools

    if not hasattr(creator, "HcceCoopFitness"):
        creator.create("HcceCoopFitness", base.Fitness, weights=(1.0,))
        creator.create("HcceCoopIndividual", list, fitness=creator.HcceCoopFitness)
    random.seed(seed)
    rng = np.random.default_rng(seed)
    targets = separable_targets(DIMS, seed)
    names = list(DIMS)

    def score(parts: dict[str, list]) -> float:
        return 1.0 - sum(float(np.mean((np.asarray(parts[n]) - targets[n]) ** 2)) for n in names)

    def mutate(ind):
        tools.mutGaussian(ind, mu=0.0, sigma=0.1, indpb=0.1)
        ind[:] = np.clip(ind, 0.0, 1.0).tolist()
        return (ind,)

    tb = base.Toolbox()
    tb.register("select", tools.selTournament, tournsize=3)
    tb.register("mate", tools.cxUniform, indpb=0.5)
    tb.register("mutate", mutate)
    species = {
        n: [creator.HcceCoopIndividual(rng.random(d).tolist()) for _ in range(size)]
        for n, d in DIMS.items()
    }
    reps = {n: species[n][0] for n in names}
    used, best, curve = 0, -np.inf, []
    while used < budget:
        next_reps = {}
        for n in names:
            if curve:  # generation 0 evaluates the random start
                offspring = [tb.clone(i) for i in tb.select(species[n], len(species[n]))]
                for a, b in zip(offspring[::2], offspring[1::2], strict=False):
                    if random.random() < 0.6:
                        tb.mate(a, b)
                for i in offspring:
                    tb.mutate(i)
                species[n] = offspring
            for ind in species[n]:
                ind.fitness.values = (score({**reps, n: ind}),)
                used += 1
            next_reps[n] = tools.selBest(species[n], 1)[0]
            best = max(best, next_reps[n].fitness.values[0])
        reps = next_reps
        curve.append((used, best))
    return curve


def _needed(curve: list[tuple[int, float]], tol: float) -> int | None:
    return next((used for used, best in curve if best >= 1.0 - tol), None)


def compare_with_deap(
    seeds: int = 5, budget: int = 6000, size: int = 30, tol: float = 1e-3
) -> list[dict]:
    """Per seed: best score and evaluations to reach ``1 - tol`` for hcce and DEAP."""
    rows = []
    for seed in range(seeds):
        h, d = hcce_curve(seed, budget, size), deap_curve(seed, budget, size)
        rows.append(
            {
                "seed": seed,
                "hcce_best": h[-1][1],
                "hcce_needed": _needed(h, tol),
                "deap_best": d[-1][1],
                "deap_needed": _needed(d, tol),
            }
        )
    return rows


def run(quick: bool = False, console=None) -> None:
    """Print the bookkeeping time at paper scale and the DEAP comparison table."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    b = bookkeeping(scale=0.1 if quick else 1.0, epochs=2 if quick else 5)
    console.print(
        f"coevo bookkeeping per epoch ({'quick' if quick else 'paper scale'}): "
        f"{b.bookkeeping_s * 1e3:.1f} ms (epoch {b.epoch_s * 1e3:.1f} ms, evaluator "
        f"{b.evaluator_s * 1e3:.1f} ms, {b.evaluations:.0f} evaluations); target < 500 ms"
    )
    try:
        import deap  # noqa: F401
    except ImportError:
        console.print("DEAP is not installed (pip install deap): comparison skipped")
        return
    rows = compare_with_deap(seeds=2 if quick else 5, budget=800 if quick else 6000)
    table = Table(title="hcce vs DEAP cooperative coevolution, same evaluation budget")
    for col in ("seed", "hcce best", "hcce evals to 1e-3", "DEAP best", "DEAP evals to 1e-3"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            str(r["seed"]),
            f"{r['hcce_best']:.6f}",
            str(r["hcce_needed"] or "-"),
            f"{r['deap_best']:.6f}",
            str(r["deap_needed"] or "-"),
        )
    console.print(table)
