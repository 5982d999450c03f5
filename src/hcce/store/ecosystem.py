"""The run store and the coevo engine together: checkpoint, log and resume an evolution.

:func:`evolve` is the loop a CLI runs::

    with RunDir.create(out, config_text, "wm-ss", seed=7, resume=True) as run:
        state = evolve(run, engine, evaluate, n_epochs=70, on_epoch=progress)
        save_coevo_champion(run, coevo.select_champion(engine, state, evaluate), model_toml)
        run.finish({"best_score": state.best_score})

Per epoch it appends the engine's log to the metrics database, then checkpoints the whole
ecosystem (:func:`hcce.coevo.to_data`) as checkpoint ``state.epoch`` (= epochs completed, so
``epoch_000003`` is the state after metrics epochs 0, 1, 2). Resuming loads the newest
checkpoint (refusing a damaged one), drops metrics of later epochs and goes on; since the RNG
state is ``(seed, epoch)``, the result equals an uninterrupted run bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from .champion import save_champion
from .errors import fail
from .rundir import RunDir

if TYPE_CHECKING:  # the engine imports JAX; importing the store must not (docs/model.md §10)
    from .. import coevo

OnEpoch = Callable[["coevo.EcoState", dict], None]


def save_state(run: RunDir, engine: coevo.Engine, state: coevo.EcoState) -> Path:
    """Checkpoint ``state`` as epoch ``state.epoch``."""
    from .. import coevo

    arrays, meta = coevo.to_data(engine.hierarchy, state)
    return run.save_checkpoint(state.epoch, arrays, meta)


def load_state(
    run: RunDir, engine: coevo.Engine, epoch: int | None = None
) -> coevo.EcoState | None:
    """The ecosystem of checkpoint ``epoch`` (default: the newest; ``None`` if none),
    checked against the engine's hierarchy; a mismatch names the checkpoint file."""
    from .. import coevo

    ckpt = run.load_latest() if epoch is None else run.load_checkpoint(epoch)
    if ckpt is None:
        return None
    try:
        state = coevo.from_data(engine.hierarchy, ckpt.arrays, ckpt.meta)
    except coevo.CoevoError as e:
        raise fail(ckpt.path, str(e)) from e
    if state.seed != run.seed:
        raise fail(ckpt.path, f"checkpoint seed {state.seed} differs from the run's {run.seed}")
    return state


def log_rows(log: Mapping) -> tuple[dict, dict, dict]:
    """An engine epoch log as :meth:`Metrics.append` arguments (species, measures, epoch)."""
    species = {}
    for name, st in log["species"].items():
        overall = {
            "best": st["best"],
            "mean": st["mean"],
            "median": st["median"],
            "diversity": st["diversity"],
            "distinct_ids_used": st.get("used_ids"),
        }
        # Task "" is eq. (1)'s product; the engine's per-task f_{s,t} (eq. 2) go beside it.
        tasks = {t: dict(v) for t, v in (st.get("tasks") or {}).items()}
        species[name] = {"": overall, **tasks} if tasks else overall
    values = {
        "evaluations": log.get("n_evaluations"),
        "assemblies": log.get("n_assemblies"),
        "coverage": log.get("n_coverage"),
        "best_score": log.get("best_score"),
    }
    return species, dict(log.get("best_measures", {})), values


def record_epoch(
    run: RunDir, engine: coevo.Engine, state: coevo.EcoState, log: Mapping, wall_time: float
) -> None:
    """Metrics first, then the checkpoint: the checkpoint is what marks the epoch complete,
    and a resume re-runs (and upserts) any epoch whose metrics outlived its checkpoint."""
    species, measures, values = log_rows(log)
    run.metrics().append(int(log["epoch"]), species, measures, wall_time=wall_time, **values)
    save_state(run, engine, state)


def evolve(
    run: RunDir,
    engine: coevo.Engine,
    evaluate: coevo.Evaluate,
    n_epochs: int,
    *,
    on_epoch: OnEpoch | None = None,
    stop: Callable[[coevo.EcoState], bool] | None = None,
) -> coevo.EcoState:
    """Run (or resume) until ``n_epochs`` epochs are complete, checkpointing each one, or
    until ``stop(state)`` says so. ``stop`` is asked before every epoch, so a resumed run
    asks it again where an uninterrupted one last did and stops where that one stopped."""
    from .. import coevo

    run._check_writable()
    state = load_state(run, engine)
    if state is None:
        state = coevo.init(engine, run.seed)
    run.metrics().truncate_after(state.epoch - 1)
    while state.epoch < n_epochs and not (stop is not None and stop(state)):
        t0 = time.perf_counter()
        state, log = coevo.epoch(engine, state, evaluate)
        record_epoch(run, engine, state, log, time.perf_counter() - t0)
        if on_epoch is not None:
            on_epoch(state, log)
    return state


def champion_data(champion: coevo.Champion) -> dict:
    """``save_champion`` keyword arguments from an engine :class:`~hcce.coevo.Champion`."""
    return {
        "genomes": dict(champion.genomes),
        "ids": dict(champion.ids),
        "reevaluation": {
            "score": champion.score,
            "lifetime_scores": [float(x) for x in champion.lifetime_scores],
            "candidate_scores": [float(x) for x in champion.candidate_scores],
            "candidate_ids": champion.candidate_ids.tolist(),
        },
    }


def save_coevo_champion(
    run: RunDir, champion: coevo.Champion, model: str | Mapping, meta: Mapping | None = None
) -> Path:
    """The run's champion (genomes, model, re-evaluation numbers, seed, commit)."""
    data = champion_data(champion)
    return save_champion(run, data.pop("genomes"), model, meta=meta, **data)
