"""What the env step changes in an evolution's next epoch: the XLA and the native env step
(``[evaluation] env``) side by side on the batch a run's checkpoint asks for.

For each checkpoint epoch given, the next epoch's assemblies (built as ``hcce run`` builds them)
are evaluated under both steps, both tables are told to the engine, and the script prints one
JSON line comparing what evolution would do with each: the share of rows with every measure
equal, the largest measure difference, whether the epoch's best assembly is the same, the top
species' score of every assembly (how many rose, fell, stayed; the median relative change; how
many changed by more than 1e-3 each way), per species the share of equal fitness values and
whether the ranking and its top five are the same, and which species' populations the
following epoch's variation makes differently.

The two steps compute the same equations to the last bits (docs/performance.md), so a
difference here is a perturbation of rounding size; whether it leans one way (a run evolved
under one step scoring higher under it) is what this measures. docs/studies.md gives the
results. Usage (the project's venv; a few minutes an epoch on 2 cores):

    python scripts/env_step_selection.py RUN_DIR EPOCH [EPOCH ...]
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path


def compare(run_dir: Path, epochs: list[int]) -> None:
    from hcce.xla_setup import configure_cli_compilation_cache, configure_host_devices

    configure_host_devices(2)
    configure_cli_compilation_cache()
    import numpy as np

    from hcce import coevo, store
    from hcce.coevo.fitness import ranking, top_scores
    from hcce.experiments.evaluator import Evaluator, distinct_networks
    from hcce.experiments.runner import prepare, resolve_experiment, resolve_sources
    from hcce.store.ecosystem import load_state

    run = store.RunDir.open(run_dir)
    exp0 = resolve_experiment(run_dir / "config.toml")
    meta = run.info.get("meta") or {}
    sources = resolve_sources(exp0, run_dir, meta.get("source_dirs", {}))
    engine = prepare(exp0, sources, "jax").engine
    evaluators = {}
    for env in ("xla", "native"):
        ev = dataclasses.replace(exp0.evaluation, env=env)
        exp = dataclasses.replace(exp0, evaluation=ev)
        evaluators[env] = Evaluator(exp, "native", lifetimes=ev.lifetimes)
    h = engine.hierarchy
    for e in epochs:
        state = load_state(run, engine, e)
        asked = coevo.ask(engine, state, functools.partial(distinct_networks, exp0.model))
        out = {}
        for env, evaluate in evaluators.items():
            started = time.perf_counter()
            measures = coevo.evaluate_batch(evaluate, asked.batch, asked.key, asked.chunk_size)
            new, log = coevo.tell(engine, state, asked, measures)
            # the table per assembly, as tell expands it, for every assembly's score
            full = {
                task: {m: np.asarray(v)[asked.expand] for m, v in ms.items()}
                for task, ms in measures.items()
            }
            score = top_scores(h, full, asked.assemblies.n_unique)[0]
            seconds = round(time.perf_counter() - started)
            out[env] = dict(measures=measures, state=new, log=log, score=score, seconds=seconds)
        x, n = out["xla"], out["native"]
        same_rows = np.ones(asked.size, bool)
        gap = 0.0
        for task, ms in x["measures"].items():
            for m, v in ms.items():
                a, b = np.asarray(v, float), np.asarray(n["measures"][task][m], float)
                same_rows &= (a == b) | (np.isnan(a) & np.isnan(b))
                gap = max(gap, float(np.nanmax(np.abs(a - b))))
        d = n["score"] - x["score"]
        rel = np.abs(d) / np.maximum(np.abs(x["score"]), 1e-300)
        changed = d != 0
        species = {}
        for name in h.names:
            fx, fn = x["state"].fitness[name], n["state"].fitness[name]
            rx = ranking(fx, x["state"].secondary[name])
            rn = ranking(fn, n["state"].secondary[name])
            species[name] = dict(
                fitness_same=float(np.mean(fx == fn)),
                ranking_same=bool(np.array_equal(rx, rn)),
                top5_same=bool(np.array_equal(rx[:5], rn[:5])),
                up=int(np.sum(fn > fx)),
                down=int(np.sum(fn < fx)),
            )
        pops = {env: coevo.ask(engine, o["state"]).populations for env, o in out.items()}
        differ = [
            name
            for name, a, b in zip(h.names, pops["xla"], pops["native"], strict=True)
            if not np.array_equal(a, b)
        ]
        line = dict(
            run=str(run_dir),
            epoch=e,
            rows=asked.size,
            rows_same=float(same_rows.mean()),
            max_measure_gap=gap,
            best_same=x["log"]["best_assembly"] == n["log"]["best_assembly"],
            scores=dict(
                n=int(d.size),
                up=int(np.sum(d > 0)),
                down=int(np.sum(d < 0)),
                same=int(np.sum(~changed)),
                median_rel=float(np.median(rel[changed])) if changed.any() else 0.0,
                big_up=int(np.sum((d > 0) & (rel > 1e-3))),
                big_down=int(np.sum((d < 0) & (rel > 1e-3))),
            ),
            next_populations_differ=differ,
            seconds={env: o["seconds"] for env, o in out.items()},
            species=species,
        )
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: python scripts/env_step_selection.py RUN_DIR EPOCH [EPOCH ...]")
    compare(Path(sys.argv[1]), [int(a) for a in sys.argv[2:]])
