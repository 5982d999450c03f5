"""The run store and the coevo engine together: checkpoint, log and resume an evolution.

The loop itself is the runner's (:mod:`hcce.experiments.loop`); the store only persists::

    with RunDir.create(out, config_text, "wm-ss", seed=7, resume=True) as run:
        state = resume_point(run, engine)                   # None: a fresh run
        ...                                                 # ask, evaluate, tell
        record_epoch(run, engine, state, log, wall_time)    # after every epoch
        save_coevo_champion(run, coevo.select_champion(engine, state, evaluate), model_toml)
        run.finish({"best_score": state.best_score})

Per epoch :func:`record_epoch` appends the engine's log to the metrics database, then
checkpoints the whole ecosystem (:func:`hcce.coevo.to_data`) as checkpoint ``state.epoch``
(= epochs completed, so ``epoch_000003`` is the state after metrics epochs 0, 1, 2); the
checkpoint's record keeps a copy of its epoch's metrics rows. Resuming (:func:`resume_point`)
loads the newest checkpoint (refusing a damaged one), drops metrics of later epochs, rebuilds
from those copies any earlier epoch the database lost (refusing when a copy is gone with a
pruned checkpoint) and goes on; since the RNG state is ``(seed, epoch)``, the result equals an
uninterrupted run bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import faults
from .champion import save_champion
from .errors import fail
from .metrics import db_value
from .rundir import RunDir

if TYPE_CHECKING:  # the engine imports JAX; importing the store must not (docs/model.md §10)
    from .. import coevo


def save_state(
    run: RunDir, engine: coevo.Engine, state: coevo.EcoState, metrics: Mapping | None = None
) -> Path:
    """Checkpoint ``state`` as epoch ``state.epoch``; ``metrics``: the epoch's metrics rows
    (:func:`metrics_copy`), kept in the record so a lost database can be rebuilt."""
    from .. import coevo

    arrays, meta = coevo.to_data(engine.hierarchy, state)
    if metrics is not None:
        meta = {**meta, METRICS_COPY: dict(metrics)}
    return run.save_checkpoint(state.epoch, arrays, meta)


METRICS_COPY = "metrics"


def _plain(obj: object) -> object:
    """JSON-safe, every number as the database stores it (:func:`.metrics.db_value`: NaN as
    null, numpy scalars as Python ones)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, bool | int | float | np.generic):
        return db_value(obj)
    return obj


def metrics_copy(species: Mapping, measures: Mapping, values: Mapping, wall_time: float) -> dict:
    """One epoch's :meth:`Metrics.append` arguments as plain JSON."""
    return _plain(
        {"species": species, "measures": measures, "values": {**values, "wall_time": wall_time}}
    )  # type: ignore[return-value]


def restore_metrics(run: RunDir, epochs_done: int) -> list[int]:
    """Rebuild the metrics of epochs ``0 .. epochs_done - 1`` the database lacks (deleted,
    emptied) from the copies in their checkpoints' records; returns the epochs rebuilt.
    Refuses, changing nothing, when a lost epoch's checkpoint (or its copy) is gone."""
    metrics = run.metrics()
    have = set(metrics.epochs()["epoch"].tolist())
    lost = [e for e in range(epochs_done) if e not in have]
    copies, gone = {}, []
    available = set(run.checkpoints.epochs())
    for e in lost:
        copy = None
        if e + 1 in available:
            copy = run.checkpoints.read_record(e + 1).get("meta", {}).get(METRICS_COPY)
        if copy is None:
            gone.append(e)
        else:
            copies[e] = copy
    if gone:
        raise fail(
            metrics.path,
            f"the metrics of {_spans(gone)} of the {epochs_done} complete epochs are missing "
            "and cannot be rebuilt (their checkpoints are pruned or hold no copy); refusing "
            "to go on with a partial record: restore the file",
        )
    for e, copy in copies.items():
        values = dict(copy.get("values", {}))
        metrics.append(e, copy.get("species", {}), copy.get("measures", {}), **values)
    return sorted(copies)


def _spans(epochs: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"epochs 0-2, 5"``."""
    parts, start = [], epochs[0]
    for a, b in zip(epochs, [*epochs[1:], None], strict=True):
        if b != a + 1:
            parts.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ("epoch " if len(epochs) == 1 else "epochs ") + ", ".join(parts)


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
    faults.point("metrics", state.epoch)
    save_state(run, engine, state, metrics_copy(species, measures, values, wall_time))


def resume_point(run: RunDir, engine: coevo.Engine) -> coevo.EcoState | None:
    """Where a run goes on: its newest checkpoint's ecosystem (``None`` for a fresh run),
    with the metrics database made to hold exactly the complete epochs before it (later
    epochs dropped, lost ones rebuilt from the checkpoints' copies). Refuses a read-only run
    before anything is changed."""
    run._check_writable()
    state = load_state(run, engine)
    done = 0 if state is None else state.epoch
    run.metrics().truncate_after(done - 1)
    restore_metrics(run, done)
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
