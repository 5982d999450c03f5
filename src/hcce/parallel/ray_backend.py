"""The ``ray`` backend: an epoch's chunks evaluated by Ray actors that keep an evaluator warm.

Start-up (before any work): start a local cluster (no address) or join one (``"auto"``,
``HOST:PORT``, ``ray://...``); create ``workers`` actors of ``cpus_per_worker`` CPUs each, with
``HCCE_THREADS`` and ``XLA_FLAGS`` limited to those CPUs (:func:`.worker.worker_env`, set
through the actor's ``runtime_env`` so they hold before JAX is imported); the experiment's
text is put in the object store once and every actor builds its evaluator from it. Each
actor reports its hcce and JAX versions and its brain step; a mismatch with the driver is a
:class:`BackendError` (one line) before any chunk is sent.

Per epoch, :meth:`RayBackend.map` keeps every actor busy with up to ``depth`` chunks (the
first free actor takes the next chunk), all with the epoch's key. Fault tolerance, with the
same numbers whatever happens (a row depends on its genomes and the key alone, and every
chunk has the one compiled shape):

* an actor that dies (``RayActorError``: killed, crashed, its node lost) is replaced by a
  fresh actor from the same shipped experiment; its chunks go back to the queue, first in
  line, for whichever actor is free (up to ``max_attempts`` failures per chunk);
* a straggler: a chunk running longer than ``straggler_factor`` times the median chunk time
  (at least ``straggler_min_s``) is submitted again to the least-loaded other actor with room;
  the first result wins, the other copy is cancelled or ignored.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import statistics
import threading
import time
import warnings
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

import hcce

from .errors import BackendError
from .worker import EvaluatorWorker, encode_key, worker_env

TIMEOUT_ENV = "HCCE_RAY_START_TIMEOUT"
DEFAULT_START_TIMEOUT_S = 300.0
PROGRESS_EVERY_S = 10.0


def start_timeout(given: float | None = None) -> float:
    """How long workers may take to start: ``given``, else ``HCCE_RAY_START_TIMEOUT``
    (seconds), else 300 s (a cold start, JAX import and evaluator build, takes ~50 s on
    2 loaded cores)."""
    if given is not None:
        return float(given)
    text = os.environ.get(TIMEOUT_ENV, "")
    if not text:
        return DEFAULT_START_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise BackendError(f"{TIMEOUT_ENV}={text!r}: expected a number of seconds > 0")
    return value


def connect(address: str | None, num_cpus: int | None = None) -> bool:
    """Join the Ray cluster at ``address`` (``"auto"``, ``HOST:PORT``, ``ray://...``) or, with
    none, start a local one of ``num_cpus`` CPUs (default all); True if this call started or
    joined it (and its caller shuts it down). A process already connected (its own
    ``ray.init``) is used as it is. Failing is one :class:`BackendError` line."""
    import logging

    ray = import_ray()
    if ray.is_initialized():
        return False
    if address not in (None, "auto") and not address.startswith("ray://"):
        _check_reachable(address)
    if address is None:
        n = num_cpus or os.cpu_count() or 1
        kwargs = {"address": "local", "num_cpus": n, "include_dashboard": False}
    else:
        kwargs = {"address": address}
    # ray.init sets the driver's SIGTERM handler to sys.exit; the caller's is put back, so that
    # under the CLI a SIGTERM stops the run as Ctrl-C does (interrupted, resumable, one line).
    main = threading.current_thread() is threading.main_thread()
    sigterm = signal.getsignal(signal.SIGTERM) if main else None
    try:
        with warnings.catch_warnings():
            # Ray forks its daemons with a preexec_fn; JAX warns at any fork of a process that
            # imported it, but the children exec Ray's binaries at once.
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            ray.init(**kwargs, log_to_driver=False, logging_level=logging.WARNING)
    except Exception as exc:
        where = "start a local Ray cluster" if address is None else f"join Ray at {address}"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BackendError(f"cannot {where}: {first}") from None
    finally:
        if main and sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    return True


def import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError('the ray backend needs the ray extra: pip install "hcce[ray]"') from None
    return ray


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A ``HOST:PORT`` address that nothing listens on fails now, not after Ray's retries."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise BackendError(f"address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise BackendError(f"cannot reach a Ray cluster at {address}: {exc}") from None


@dataclass
class _Task:
    index: int
    slot: int
    generation: int
    started: float


class RayBackend:
    """``evaluate(batch, key)`` and ``evaluate.map(chunks, key)`` on Ray actors."""

    name = "ray"
    depth = 2  # chunks in flight per actor: the next one is queued while one runs

    def __init__(
        self,
        factory: Callable,
        experiment_text: str,
        brain: str,
        lifetimes: int,
        *,
        address: str | None = None,
        workers: int | None = None,
        cpus_per_worker: int | None = None,
        gpus_per_worker: float = 0.0,
        start_timeout_s: float | None = None,
        on_start: Callable[[str], None] | None = None,
        max_attempts: int = 3,
        straggler_factor: float = 5.0,
        straggler_min_s: float = 30.0,
    ) -> None:
        if workers is not None and workers < 1:
            raise BackendError(f"workers must be >= 1, got {workers}")
        ray = self._ray = import_ray()
        self.max_attempts = max_attempts
        self.straggler_factor, self.straggler_min_s = straggler_factor, straggler_min_s
        self._times: list[float] = []
        self.replaced = 0  # actors replaced after dying
        self.resubmitted = 0  # straggling chunks sent to a second actor
        self._started = self._connect(address, workers, cpus_per_worker)
        self.address = address or "local"
        total = int(ray.cluster_resources().get("CPU", 0))
        self.workers = workers or max(1, total // (cpus_per_worker or 1))
        self.cpus = cpus_per_worker or max(1, total // self.workers)
        if self.workers * self.cpus > total:
            self.close()
            raise BackendError(
                f"{self.workers} workers x {self.cpus} CPUs need {self.workers * self.cpus} "
                f"CPUs; the Ray cluster at {self.address} has {total}"
            )
        env = worker_env(self.cpus, compile_cache_dir())
        self._options = {
            "num_cpus": self.cpus,
            "num_gpus": gpus_per_worker,
            "max_restarts": 0,  # a dead actor is replaced by a fresh one (_replace)
            "runtime_env": {"env_vars": env},
        }
        self._args = (factory, ray.put(experiment_text), brain, lifetimes, env)
        self._cls = ray.remote(EvaluatorWorker)
        self._actors = [self._cls.options(**self._options).remote(*self._args)
                        for _ in range(self.workers)]  # fmt: skip
        self._generation = [0] * self.workers
        try:
            self.infos = self._check_workers(start_timeout(start_timeout_s), on_start)
        except BaseException:
            self.close()
            raise
        self.brain = self.infos[0]["brain"]
        # The chunk shape comes from the evaluating devices, not the driver's: every worker
        # compiles the one shape (_checked makes them agree).
        self.chunk_size = int(self.infos[0]["chunk_size"])

    # -- start-up -------------------------------------------------------------------------

    def _connect(self, address: str | None, workers: int | None, cpus: int | None) -> bool:
        """Join or start a cluster (:func:`connect`) sized for ``workers`` of ``cpus``."""
        n = os.cpu_count() or 1
        if workers:
            n = workers * (cpus or max(1, n // workers))
        return connect(address, n)

    def _spawn(self):
        """A replacement actor; its evaluator is built before the first chunk it is sent
        (an actor runs its calls in order)."""
        actor = self._cls.options(**self._options).remote(*self._args)
        actor.start.remote()
        return actor

    def _check_workers(self, timeout: float, on_start: Callable[[str], None] | None) -> list:
        """Wait for every worker's process, then its evaluator, saying how far they are every
        ``PROGRESS_EVERY_S`` seconds; past ``timeout`` one line names a worker that is not
        ready and what it was doing."""
        ray = self._ray
        n = self.workers
        up = {a.pid.remote(): i for i, a in enumerate(self._actors)}
        built = {a.start.remote(): i for i, a in enumerate(self._actors)}
        procs: dict[int, dict] = {}
        infos: dict[int, dict] = {}
        t0 = last = time.monotonic()
        while len(infos) < n:
            left = t0 + timeout - time.monotonic()
            if left <= 0:
                raise BackendError(self._not_started(timeout, procs, infos))
            waiting = [r for r, i in up.items() if i not in procs]
            waiting += [r for r, i in built.items() if i not in infos]
            ready, _ = ray.wait(waiting, num_returns=len(waiting), timeout=min(1.0, left))
            try:
                for ref in ready:
                    if ref in up:
                        procs[up[ref]] = ray.get(ref)
                    else:
                        infos[built[ref]] = ray.get(ref)
            except ray.exceptions.RayError as exc:
                first = str(exc).strip().splitlines()[-1]
                raise BackendError(
                    f"a Ray worker failed to start (is hcce installed?): {first}"
                ) from None
            now = time.monotonic()
            if on_start is not None and len(infos) < n and now - last >= PROGRESS_EVERY_S:
                last = now
                on_start(f"Ray workers: {len(procs)} of {n} processes up, {len(infos)} of {n} "
                         f"evaluators built ({now - t0:.0f} s of {timeout:g} s)")  # fmt: skip
        if on_start is not None and time.monotonic() - t0 >= PROGRESS_EVERY_S:
            on_start(f"Ray workers: {n} of {n} ready in {time.monotonic() - t0:.0f} s")
        return self._checked([infos[i] for i in range(n)])

    def _not_started(self, timeout: float, procs: Mapping, infos: Mapping) -> str:
        for i in range(self.workers):
            if i in infos:
                continue
            head = f"Ray worker {i + 1} of {self.workers} did not start within {timeout:g} s"
            if i not in procs:
                doing = (f"its process never came up (waiting for {self.cpus} free CPUs on "
                         f"the cluster at {self.address}, or for Ray to launch it)")  # fmt: skip
            else:
                where = f"pid {procs[i]['pid']} on {procs[i]['node']}"
                doing = f"its process ({where}) was still building the evaluator"
            return f"{head}: {doing}; {TIMEOUT_ENV} sets the limit (seconds)"
        return f"the Ray workers did not start within {timeout:g} s"  # pragma: no cover

    def _checked(self, infos: list[dict]) -> list[dict]:
        import jax

        for info in infos:
            where = f"worker on {info['node']} (pid {info['pid']})"
            if info["version"] != hcce.__version__:
                raise BackendError(
                    f"{where} runs hcce {info['version']}, this driver hcce {hcce.__version__}: "
                    "install the same version on every node"
                )
            if info["error"]:
                raise BackendError(f"{where} cannot build the evaluator: {info['error']}")
            if info.get("jax") != jax.__version__:
                raise BackendError(
                    f"{where} runs jax {info.get('jax')}, this driver jax {jax.__version__}: "
                    "results are bit-identical only for one XLA version"
                )
        brains = sorted({info["brain"] for info in infos})
        if len(brains) > 1:
            raise BackendError(
                f"the workers resolved the brain step differently ({', '.join(brains)}): "
                "pass --brain jax or --brain native"
            )
        from hcce.brain.build_class import differences

        chunks = sorted({info["chunk_size"] for info in infos})
        if len(chunks) > 1:
            raise BackendError(
                f"the workers' devices size evaluation chunks differently "
                f"({', '.join(map(str, chunks))} assemblies): one "
                "chunk shape is compiled for all of them; give every worker the same device"
            )
        for info in infos[1:]:  # one build class, or a chunk's numbers depend on its worker
            diff = differences(infos[0]["build"], info["build"])
            if diff:
                raise BackendError(
                    f"worker on {info['node']} (pid {info['pid']}) is of another build class "
                    f"than the one on {infos[0]['node']} ({'; '.join(diff)}): results would "
                    "depend on which worker evaluates which chunk; use nodes of one kind"
                )
        return infos

    # -- evaluation -----------------------------------------------------------------------

    def __call__(self, batch: Mapping[str, np.ndarray], key) -> dict:
        return self.map([batch], key)[0]

    def map(self, chunks: Sequence[Mapping[str, np.ndarray]], key) -> list[dict]:
        """Measures of every chunk, in order; all with ``key``, spread over the actors."""
        ray = self._ray
        lost = (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError)
        key_data, impl = encode_key(key)
        results: list[dict | None] = [None] * len(chunks)
        pending = deque(range(len(chunks)))
        inflight: dict = {}
        copies: Counter = Counter()
        failures: Counter = Counter()
        load = [0] * self.workers

        def submit(index: int, slot: int) -> None:
            ref = self._actors[slot].evaluate.remote(chunks[index], key_data, impl)
            inflight[ref] = _Task(index, slot, self._generation[slot], time.perf_counter())
            copies[index] += 1
            load[slot] += 1

        remaining = len(chunks)
        while remaining:
            while pending and min(load) < self.depth:
                submit(pending.popleft(), load.index(min(load)))
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
            if not ready:
                self._resubmit_stragglers(inflight, copies, load, results, submit)
                continue
            task = inflight.pop(ready[0])
            copies[task.index] -= 1
            load[task.slot] -= 1
            try:
                out = ray.get(ready[0])
            except lost as exc:
                self._replace(task.slot, task.generation)
                if results[task.index] is None and copies[task.index] == 0:
                    failures[task.index] += 1
                    if failures[task.index] >= self.max_attempts:
                        raise BackendError(
                            f"chunk {task.index} lost {failures[task.index]} workers; "
                            f"giving up: {str(exc).strip().splitlines()[0]}"
                        ) from None
                    pending.appendleft(task.index)
                continue
            if results[task.index] is None:
                results[task.index] = out
                remaining -= 1
                self._times.append(time.perf_counter() - task.started)
        for ref in inflight:  # duplicates of chunks already done
            self._cancel(ref)
        return results

    def _resubmit_stragglers(self, inflight, copies, load, results, submit) -> None:
        """Late chunks (no copy elsewhere yet) to the least-loaded other actor with room."""
        if len(self._times) < 2:
            return
        limit = max(self.straggler_min_s, self.straggler_factor * statistics.median(self._times))
        now = time.perf_counter()
        for task in list(inflight.values()):
            late = now - task.started > limit
            if not late or results[task.index] is not None or copies[task.index] != 1:
                continue
            others = [s for s in range(self.workers) if s != task.slot and load[s] < self.depth]
            if others:
                submit(task.index, min(others, key=load.__getitem__))
                self.resubmitted += 1

    def _replace(self, slot: int, generation: int) -> None:
        """A fresh actor in ``slot`` (once per death: its other chunks fail the same way)."""
        if self._generation[slot] != generation:
            return
        self._cancel_actor(self._actors[slot])
        self._actors[slot] = self._spawn()
        self._generation[slot] += 1
        self.replaced += 1

    def _cancel(self, ref) -> None:
        with contextlib.suppress(Exception):  # finished, or not cancellable: result ignored
            self._ray.cancel(ref)

    def _cancel_actor(self, actor) -> None:
        with contextlib.suppress(Exception):  # already gone
            self._ray.kill(actor, no_restart=True)

    # -- bookkeeping ----------------------------------------------------------------------

    def actors(self) -> list:
        """The live actor handles (the fault test kills one)."""
        return list(self._actors)

    def describe(self) -> dict:
        return {
            "evaluation": self.name,
            "address": self.address,
            "workers": self.workers,
            "cpus_per_worker": self.cpus,
            "chunk_size": self.chunk_size,
            "nodes": sorted({info["node"] for info in self.infos}),
            "ray": self._ray.__version__,
            "build": self.infos[0]["build"],
        }

    def close(self) -> None:
        for actor in getattr(self, "_actors", []):
            self._cancel_actor(actor)
        self._actors = []
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def compile_cache_dir() -> str | None:
    """The driver's persistent compile cache, if it has one (actors then share it)."""
    import jax

    path = jax.config.jax_compilation_cache_dir
    return str(path) if path else None
