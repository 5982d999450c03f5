"""Benchmark: seconds per epoch on the ``local`` and the ``ray`` backend (1 and 2 workers).

One demo-size epoch (``demo-motor``: up to 136 assemblies, chunks of 32, 800 steps per
lifetime) measured side by side on this machine, on one local Ray cluster of all its CPUs:
``local`` (the in-process evaluator: the native kernel's threads or XLA use the cores), ``ray``
with 1 worker (all CPUs) and with 2 workers (half each). Each backend first runs an untimed
epoch (compilation, actor start-up), then the next epoch is timed (best of ``repeats``). Ray's
overhead is ``t_ray - t_local``, also as a fraction of ``t_local``; the epoch's measures must
be bit-identical across the three (docs/model.md §8), which the table reports too.
"""

from __future__ import annotations

import os
import time

from rich.console import Console
from rich.table import Table

QUICK = """
format_version = 1
name = "bench-parallel-quick"
epochs = 2
[model]
motor = "SC"
links = ["distance->A", "light->A", "A->SC"]
[model.agents.A]
e_grid = [3, 3]
i_grid = [1, 1]
[model.agents.SC]
e_grid = [2, 2]
i_grid = [1, 1]
[world]
pair_steps = 20
cue_steps = 5
trials = 1
[evaluation]
chunk_size = 8
[tasks]
ss = "ss"
[ps]
size = 4
[species.top]
members = ["A", "SC", "distance->A", "light->A", "A->SC"]
size = 12
fitness = { ss = "E_tr" }
"""


def _epoch_seconds(setup, evaluate, repeats: int) -> tuple[float, dict]:
    from hcce import coevo

    state = coevo.init(setup.engine, seed=0)
    state, _ = coevo.epoch(setup.engine, state, evaluate)  # compile / warm up
    best, log = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        _, log = coevo.epoch(setup.engine, state, evaluate)
        best = min(best, time.perf_counter() - start)
    return best, log


def measure(
    quick: bool = False, brain: str | None = None, repeats: int = 2, experiment: str | None = None
) -> dict:
    """Seconds per epoch per backend, and whether their epoch logs agree bit for bit.
    ``experiment``: a shipped name or file without source runs (default ``demo-motor``;
    ``motor`` is the paper-scale stage 0: 740 evaluations, 2400 steps)."""
    import ray

    from hcce import parallel
    from hcce.experiments.evaluator import backend_evaluator
    from hcce.experiments.runner import prepare, resolve_experiment
    from hcce.experiments.spec import experiment_from_text
    from hcce.parallel.ray_backend import connect

    exp = experiment_from_text(QUICK) if quick else resolve_experiment(experiment or "demo-motor")
    setup = prepare(exp, {}, brain)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cpus = max(2, cpus or 1)
    seconds, logs = {}, {}
    seconds["local"], logs["local"] = _epoch_seconds(setup, setup.evaluator, repeats)
    start = time.perf_counter()
    own = connect(None, cpus)  # False where a test hands it a running cluster
    cpus = min(cpus, int(ray.cluster_resources().get("CPU", cpus)))
    seconds["ray start-up"] = time.perf_counter() - start
    try:
        for workers in (1, 2):
            name = f"ray, {workers} worker{'s' if workers > 1 else ''}"
            with parallel.make_backend(
                "ray", exp, setup.backend, factory=backend_evaluator, workers=workers,
                cpus_per_worker=cpus // workers,
            ) as backend:  # fmt: skip
                seconds[name], logs[name] = _epoch_seconds(setup, backend, repeats)
    finally:
        if own:
            ray.shutdown()
    same = {name: _same(log, logs["local"]) for name, log in logs.items()}
    return {
        "seconds": seconds,
        "identical": same,
        "brain": setup.backend,
        "cpus": cpus,
        "experiment": exp.name,
    }


def _same(a: dict, b: dict) -> bool:
    return a["best_measures"] == b["best_measures"] and a["species"] == b["species"]


def run(quick: bool = False, console: Console | None = None, experiment: str | None = None) -> dict:
    """Print seconds per epoch on local and ray (1 and 2 workers) and Ray's overhead."""
    import warnings

    console = console or Console()
    with warnings.catch_warnings():  # JAX warns when Ray forks its daemons (they exec at once)
        warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
        result = measure(quick=quick, experiment=experiment)
    sec = result["seconds"]
    local = sec["local"]
    table = Table(
        title=f"one {result['experiment']} epoch, {result['brain']} brain, {result['cpus']} CPUs"
    )
    for col in ("backend", "s / epoch", "overhead s", "overhead", "bit-identical"):
        table.add_column(col, justify="left" if col == "backend" else "right")
    for name, t in sec.items():
        if name == "ray start-up":
            continue
        over = t - local
        table.add_row(
            name,
            f"{t:.3f}",
            "" if name == "local" else f"{over:+.3f}",
            "" if name == "local" else f"{over / local:+.1%}",
            "yes" if result["identical"][name] else "NO",
        )
    console.print(table)
    console.print(
        f"Ray cluster start-up (once per run, not in the epochs): {sec['ray start-up']:.1f} s; "
        "each backend's first epoch (compilation) untimed; overhead relative to local "
        "(target with 2 workers: within 15% at paper-scale epochs)"
    )
    result["overhead"] = {n: (t - local) / local for n, t in sec.items() if n.startswith("ray,")}
    return result
