"""Evaluation backends (docs/model.md §1, §8): where an epoch's assemblies are evaluated.

The coevo engine sees a plain ``evaluate(batch, key)`` callable; it never knows the backend.
A backend may also offer ``evaluate.map(chunks, key)``, which the engine uses when present
to hand over all the fixed-size chunks of an epoch at once (:func:`hcce.coevo.evaluate_batch`).

* ``local`` (default): the experiment's :class:`~hcce.experiments.evaluator.Evaluator`, in
  this process, chunk after chunk (as without a backend).
* ``ray``: chunks go to Ray actors, each of which builds the evaluator once from the
  experiment's text and keeps it compiled (one chunk shape: the experiment's
  ``[evaluation] chunk_size``, the last chunk padded by the engine). Genomes travel as numpy
  arrays, the key as its raw key data. A dead or straggling actor's chunk is resubmitted, so
  the epoch completes, with the same numbers (each row depends on (genomes, key) alone).

::

    with parallel.make_backend("ray", experiment, brain="jax", workers=2) as evaluate:
        state, logs = coevo.run(engine, state, evaluate, n_epochs=10)

Ray is an optional extra (``pip install "hcce[ray]"``), imported only by the ``ray`` backend.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from .errors import BackendError

if TYPE_CHECKING:
    from hcce.experiments.spec import Experiment

    from .local import LocalBackend
    from .ray_backend import RayBackend

BACKENDS = ("local", "ray")


def make_backend(
    name: str,
    experiment: Experiment,
    brain: str,
    *,
    lifetimes: int | None = None,
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: int | None = None,
    gpus_per_worker: float = 0.0,
    start_timeout_s: float | None = None,
    on_start: Callable[[str], None] | None = None,
) -> LocalBackend | RayBackend:
    """The evaluation backend ``name`` for ``experiment`` with brain step ``brain`` (``auto``,
    ``jax``, ``native``; ``auto`` is resolved where the evaluator runs: on each Ray worker).

    ``address`` and ``workers`` are for ``ray`` only: no address starts a local Ray cluster
    on this machine, ``"auto"`` or ``HOST:PORT`` joins a running one; ``workers`` actors
    (default: one per CPU of the cluster) of ``cpus_per_worker`` CPUs (default: the cluster's
    CPUs shared out) and ``gpus_per_worker`` GPUs (Ray hides the GPUs from an actor that asks
    for none). ``start_timeout_s`` (default ``HCCE_RAY_START_TIMEOUT``, else 300 s): how long
    the workers may take to start; ``on_start`` hears their progress meanwhile. Bad input
    raises :class:`BackendError`.
    """
    lifetimes = experiment.evaluation.lifetimes if lifetimes is None else lifetimes
    if name == "local":
        if address is not None or workers is not None or gpus_per_worker:
            raise BackendError("address, workers and gpus_per_worker need the ray backend")
        from .local import LocalBackend

        return LocalBackend(experiment, brain, lifetimes)
    if name == "ray":
        from .ray_backend import RayBackend

        return RayBackend(
            experiment.text,
            brain,
            lifetimes,
            address=address,
            workers=workers,
            cpus_per_worker=cpus_per_worker,
            gpus_per_worker=gpus_per_worker,
            start_timeout_s=start_timeout_s,
            on_start=on_start,
        )
    raise BackendError(f"unknown evaluation backend {name!r}; choose one of: {', '.join(BACKENDS)}")


__all__ = ["BACKENDS", "BackendError", "make_backend"]
