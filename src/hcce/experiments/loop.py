"""The epoch loop: ask -> evaluate -> tell -> persist (docs/model.md §6, §8).

The one loop over epochs in hcce. :mod:`hcce.coevo` says what an epoch needs evaluated
(:func:`~hcce.coevo.ask`) and what follows from the measures (:func:`~hcce.coevo.tell`);
the evaluation backend (in-process, or :mod:`hcce.parallel`) evaluates; the store only
persists (:func:`hcce.store.record_epoch`) and hands back where a run stopped
(:func:`hcce.store.resume_point`). In memory (no run directory) it is the same loop::

    state, logs = evolve(engine, evaluate, 30, seed=0)              # 30 epochs, in memory
    with store.RunDir.create(out, config_text, "wm-ss", seed=7, resume=True) as run:
        state, logs = evolve(engine, evaluate, 70, run=run)         # checkpointed, resumable

``n_epochs`` counts complete epochs (``state.epoch``), not epochs still to run: a resumed
run (or a state loaded from a checkpoint) goes on to the same target and, since the RNG
state is ``(seed, epoch)``, ends where an uninterrupted one ends, bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from hcce import coevo, faults, store

OnEpoch = Callable[[coevo.EcoState, dict], None]
Stop = Callable[[coevo.EcoState], bool]


def evolve(
    engine: coevo.Engine,
    evaluate: coevo.Evaluate,
    n_epochs: int,
    *,
    state: coevo.EcoState | None = None,
    seed: int = 0,
    run: store.RunDir | None = None,
    on_epoch: OnEpoch | None = None,
    stop: Stop | None = None,
    distinct: coevo.Distinct | None = None,
) -> tuple[coevo.EcoState, list[dict]]:
    """Epochs until ``n_epochs`` are complete, or until ``stop(state)`` says so; returns the
    last state and this call's epoch logs.

    Starts from ``state``, else from ``run``'s newest checkpoint, else from a fresh ecosystem
    (``seed``, or the run's). With ``run`` every epoch is recorded (metrics, then checkpoint)
    before ``on_epoch`` hears of it. ``stop`` is asked before every epoch, so a resumed run
    asks it again where an uninterrupted one last did and stops where that one stopped.
    ``distinct`` tells :func:`~hcce.coevo.ask` which assemblies ``evaluate`` gives the same
    measures (e.g. :func:`hcce.experiments.evaluator.distinct_networks`)."""
    if run is not None:
        if state is not None:
            raise ValueError("evolve: a run resumes from its own checkpoints; give no state")
        state = store.resume_point(run, engine)
        seed = run.seed
    if state is None:
        state = coevo.init(engine, seed)
    logs: list[dict] = []
    while state.epoch < n_epochs and not (stop is not None and stop(state)):
        if not logs:  # the first epoch of a process is where its evaluator compiles
            faults.point("compile")
        t0 = time.perf_counter()
        asked = coevo.ask(engine, state, distinct)
        measures = coevo.evaluate_batch(evaluate, asked.batch, asked.key, asked.chunk_size)
        state, log = coevo.tell(engine, state, asked, measures)
        if run is not None:
            store.record_epoch(run, engine, state, log, time.perf_counter() - t0)
        logs.append(log)
        if on_epoch is not None:
            on_epoch(state, log)
    return state, logs
