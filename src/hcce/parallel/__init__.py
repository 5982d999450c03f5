"""Evaluation backends (docs/model.md §1, §8): where an epoch's assemblies are evaluated.

The coevo engine sees a plain ``evaluate(batch, key)`` callable; it never knows the backend.
A backend may also offer ``evaluate.map(chunks, key)``, which the engine uses when present
to hand over all the fixed-size chunks of an epoch at once (:func:`hcce.coevo.evaluate_batch`).

The evaluator itself comes from the caller: ``factory(experiment or its text, brain,
lifetimes) -> evaluate``, a module-level function passed by reference (the experiments layer's
``backend_evaluator``), so this package knows nothing of experiments.

* ``local`` (default): the factory's evaluator, in this process, chunk after chunk (as
  without a backend).
* ``ray``: chunks go to Ray actors, each of which builds the evaluator once (the factory,
  on the experiment's text) and keeps it compiled (one chunk shape: the experiment's
  ``[evaluation] chunk_size``, the last chunk padded by the engine). Genomes travel as numpy
  arrays, the key as its raw key data. A dead or straggling actor's chunk is resubmitted, so
  the epoch completes, with the same numbers (each row depends on (genomes, key) alone).

::

    with parallel.make_backend("ray", experiment, "jax", factory=backend_evaluator,
                               workers=2) as evaluate:
        state, logs = evolve(engine, evaluate, 10, state=state)  # hcce.experiments.loop

Ray is an optional extra (``pip install "hcce[ray]"``), imported only by the ``ray`` backend.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .errors import BackendError

if TYPE_CHECKING:
    from .local import LocalBackend
    from .ray_backend import RayBackend

BACKENDS = ("local", "ray")


def make_backend(
    name: str,
    experiment: Any,
    brain: str,
    *,
    factory: Callable[[Any, str, int], Callable],
    lifetimes: int | None = None,
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: int | None = None,
    gpus_per_worker: float = 0.0,
    start_timeout_s: float | None = None,
    on_start: Callable[[str], None] | None = None,
) -> LocalBackend | RayBackend:
    """The evaluation backend ``name`` for ``experiment`` (read here: its ``text`` and
    ``evaluation.lifetimes``) with brain step ``brain`` (``auto``, ``jax``, ``native``;
    resolved where the evaluator runs: on each Ray worker); ``factory(experiment or text,
    brain, lifetimes)`` builds the evaluator, which has a ``backend`` (the resolved brain).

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

        return LocalBackend(factory, experiment, brain, lifetimes)
    if name == "ray":
        from .ray_backend import RayBackend

        return RayBackend(
            factory,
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
