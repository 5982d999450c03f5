"""Benchmark of an actual epoch (``hcce bench epoch --run DIR``, model.md §9): the assemblies the
run's next epoch evaluates (rebuilt from its newest checkpoint exactly as ``hcce run`` builds
them: variation, coverage, distinct networks), evaluated as an epoch evaluates them
(``Evaluator.map``: chunk by chunk, 4 chunks a call under the native env step), with the native
kernel's group path on and off and with the native env step (``[evaluation] env =
"native"``), side by side in one process.

Random genomes (``hcce bench``) share nothing; an evolution's batch shares a lot: frozen
species are one individual for every assembly, a coverage row differs from the best assembly
in one species, and sorted unique assemblies put those next to each other. The group path
(``hcce.neural.native``) turns that sharing into fewer vector slots. Both paths give the same
numbers bit for bit: the benchmark hashes every chunk's measures under both and reports
whether they agree. It prints assembly-steps/s of both, their ratio, the share of (group,
agent) pairs that took the group path, and the epoch's wall time projected from the chunks
timed (and a run of the experiment's epochs at that epoch's size). ``quick``: one chunk of
a short world.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
from rich.console import Console
from rich.table import Table

from hcce.errors import HcceError


def next_epoch(run_dir: Path, quick: bool):
    """The run's experiment (with its world shortened when ``quick``), the next epoch's
    genomes ``{PS name: [K, d]}``, its evaluation key and epoch number."""
    from hcce import coevo, store
    from hcce.experiments.evaluator import distinct_networks
    from hcce.experiments.runner import prepare, resolve_experiment, resolve_sources
    from hcce.store.ecosystem import load_state

    run = store.RunDir.open(run_dir)
    exp = resolve_experiment(run_dir / "config.toml")
    sources = resolve_sources(exp, run_dir, (run.info.get("meta") or {}).get("source_dirs", {}))
    engine = prepare(exp, sources, "jax").engine
    state = load_state(run, engine)
    if state is None:
        raise HcceError(f"{run_dir}: the run has no checkpoint yet; nothing to benchmark")
    asked = coevo.ask(engine, state, functools.partial(distinct_networks, exp.model))
    if quick:
        world = dataclasses.replace(exp.world, trials=1, pair_steps=50)
        exp = dataclasses.replace(exp, world=world)
    return exp, asked.batch, asked.key, asked.epoch


def _digest(out: dict) -> str:
    h = hashlib.sha256()
    for task in sorted(out):
        for m in sorted(out[task]):
            h.update(np.ascontiguousarray(out[task][m]).tobytes())
    return h.hexdigest()


def group_share(exp, chunks: list[dict]) -> float:
    """Share of the chunks' (group, agent) pairs the native kernel takes on its group path."""
    from hcce.neural.native import native_params
    from hcce.neural.params import build_params

    modes = [np.asarray(native_params(build_params(exp.model, c)).modes) for c in chunks]
    return float(np.mean(np.concatenate(modes)))


def measure(run_dir: Path, chunks: int = 4, quick: bool = False) -> dict:
    from hcce.brain.measures import MEASURES
    from hcce.coevo.engine import batch_chunks, evaluate_batch
    from hcce.experiments.evaluator import Evaluator
    from hcce.neural.native import load

    load()  # the group path is the native kernel's: say so at once where it is missing
    exp, batch, key, epoch = next_epoch(Path(run_dir), quick)
    ev = exp.evaluation
    size = ev.chunk_size or len(next(iter(batch.values())))
    native = dataclasses.replace(exp, evaluation=dataclasses.replace(ev, env="native"))
    # group path on / off (the XLA step outside the brain), and the group path with the
    # native env step (hcce.brain.native_env: its own last bits, so its own measures)
    evaluators = {
        "groups": Evaluator(exp, "native", lifetimes=ev.lifetimes, groups=True),
        "tiles": Evaluator(exp, "native", lifetimes=ev.lifetimes, groups=False),
        "native_env": Evaluator(native, "native", lifetimes=ev.lifetimes, groups=True),
    }
    # Each variant evaluates a part as a run does (Evaluator.map: its chunks, several a call
    # where the variant merges them); a part is the most chunks any variant takes a call.
    merges = 1 if quick else max(e.merges() for e in evaluators.values())
    call = size * merges
    parts = batch_chunks(batch, call, 1 if quick else chunks)
    evaluated = lambda evaluate, part: evaluate_batch(evaluate, part, key, size)  # noqa: E731

    for evaluate in evaluators.values():  # compile all first
        jax.block_until_ready(evaluated(evaluate, parts[0]))
    seconds = {name: [] for name in evaluators}
    digests = {name: [] for name in evaluators}
    gap = 0.0  # the largest difference of a pattern measure, native env against the XLA step
    for part in parts:  # alternate the variants part by part: all see the same machine
        outs = {}
        for name, evaluate in evaluators.items():
            start = time.perf_counter()
            outs[name] = evaluated(evaluate, part)
            seconds[name].append(time.perf_counter() - start)
            digests[name].append(_digest(outs[name]))
        for task, ms in outs["groups"].items():
            for m in MEASURES:
                if m in ms:
                    gap = max(gap, float(np.max(np.abs(outs["native_env"][task][m] - ms[m]))))
    steps = call * len(exp.tasks) * ev.lifetimes * exp.world.lifetime_steps
    rate = {name: steps * len(s) / sum(s) for name, s in seconds.items()}
    n_eval = len(next(iter(batch.values())))
    # the epoch's chunks (the last padded) in parts of `merges` (the last maybe fewer)
    n_parts = -(-n_eval // size) / merges
    epoch_s = {name: n_parts * sum(s) / len(parts) for name, s in seconds.items()}
    return {
        "run": str(run_dir),
        "epoch": epoch,
        "evaluations": n_eval,
        "chunk_size": size,
        "part_size": call,
        "parts_timed": len(parts),
        "assembly_steps_per_s": rate["groups"],
        "assembly_steps_per_s_tiles_only": rate["tiles"],
        "assembly_steps_per_s_native_env": rate["native_env"],
        "group_ratio": rate["groups"] / rate["tiles"],
        "native_env_ratio": rate["native_env"] / rate["groups"],
        "native_env_max_pattern_diff": gap,
        # of the chunks, as the XLA step's variants call the kernel
        "group_share": group_share(exp, [c for p in parts for c in batch_chunks(p, size)]),
        "identical": digests["groups"] == digests["tiles"],
        "epoch_seconds": epoch_s["groups"],
        "projected_run_minutes": epoch_s["groups"] * exp.epochs / 60,
        "projected_run_minutes_native_env": epoch_s["native_env"] * exp.epochs / 60,
        "epochs": exp.epochs,
        "quick": quick,
    }


def run(
    run_dir: Path,
    chunks: int = 4,
    quick: bool = False,
    console: Console | None = None,
    as_json: bool = False,
) -> dict:
    out = measure(run_dir, chunks, quick)
    if as_json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return out
    console = console or Console()
    table = Table(title=f"epoch {out['epoch']} of {run_dir}: {out['evaluations']} evaluations")
    for col in ("native kernel", "assembly-steps/s"):
        table.add_column(col, justify="right")
    table.add_row("group path on", f"{out['assembly_steps_per_s']:,.0f}")
    table.add_row("tiles only", f"{out['assembly_steps_per_s_tiles_only']:,.0f}")
    table.add_row("group path, native env step", f"{out['assembly_steps_per_s_native_env']:,.0f}")
    console.print(table)
    for key in ("group_ratio", "group_share", "identical", "native_env_ratio",
                "native_env_max_pattern_diff", "parts_timed", "epoch_seconds",
                "projected_run_minutes", "projected_run_minutes_native_env"):  # fmt: skip
        value = out[key]
        console.print(f"  {key}: {value:.4g}" if isinstance(value, float) else f"  {key}: {value}")
    console.print(
        f"  (projection: {out['epochs']} epochs the size of this one, from the chunks timed)"
    )
    if quick:
        console.print("  (quick: one chunk of a short world; numbers are not the targets')")
    return out
