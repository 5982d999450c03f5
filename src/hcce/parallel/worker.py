"""What runs inside a Ray actor: one warm evaluator built from the experiment's text.

This module imports neither JAX nor Ray at module level: Ray imports it in a fresh worker
process to rebuild the actor class, and the thread limits (``HCCE_THREADS``, ``XLA_FLAGS``)
must be in the environment before JAX is first imported there (docs/model.md §10). The backend
also sets them through the actor's ``runtime_env``; :class:`EvaluatorWorker` applies them
again in case the process was started without it.

What travels: the experiment's TOML text and the brain step's name, once per actor; per
chunk, genomes as numpy arrays and the key as its raw key data (never our Python objects).
"""

from __future__ import annotations

import os
import socket
import sys
from collections.abc import Callable, Mapping

import numpy as np


def worker_env(cpus: int, cache_dir: str | None = None, devices: int = 1) -> dict[str, str]:
    """Environment of an actor given ``cpus`` CPUs: our kernel's threads and XLA's limited
    to them, ``devices`` XLA host devices (an evaluation actor: one, it evaluates one chunk at
    a time; a study's task: as many as the driver, so their compiled code is shared)."""
    eigen = "true" if cpus > 1 else "false"
    env = {
        "HCCE_THREADS": str(cpus),
        "OMP_NUM_THREADS": str(cpus),
        "XLA_FLAGS": (
            f"--xla_force_host_platform_device_count={devices} "
            f"--xla_cpu_multi_thread_eigen={eigen} intra_op_parallelism_threads={cpus}"
        ),
    }
    if cache_dir:  # share the driver's persistent compile cache (same filesystem only)
        env |= {
            "JAX_COMPILATION_CACHE_DIR": cache_dir,
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
        }
    return env


def encode_key(key) -> tuple[np.ndarray, str | None]:
    """A JAX key as (raw key data, implementation name); a legacy uint32 key as itself."""
    import jax
    import jax.numpy as jnp

    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(key)), str(jax.random.key_impl(key))
    return np.asarray(key), None


def decode_key(data: np.ndarray, impl: str | None):
    import jax
    import jax.numpy as jnp

    return jnp.asarray(data) if impl is None else jax.random.wrap_key_data(data, impl=impl)


class EvaluatorWorker:
    """The actor's state: the evaluator the factory builds from the experiment's text,
    compiled on the first chunk and warm afterwards (every chunk has the experiment's one
    chunk shape).

    The constructor only stores its arguments, so the driver can tell a worker whose process
    has not started (no free CPUs, Ray still launching it) from one that is building its
    evaluator (:meth:`start`: importing JAX, reading the experiment)."""

    def __init__(
        self,
        factory: Callable,
        experiment_text: str,
        brain: str,
        lifetimes: int,
        env: Mapping[str, str],
    ) -> None:
        self.env_applied = "jax" not in sys.modules
        if self.env_applied:
            os.environ.update(env)
        self.factory, self.args = factory, (experiment_text, brain, lifetimes)
        self.error = None
        self.brain = brain
        self.evaluator = None

    def start(self) -> dict:
        """Build the evaluator (once) and say who this worker is (:meth:`info`)."""
        if self.evaluator is None and self.error is None:
            try:
                self.evaluator = self.factory(*self.args)
                self.brain = self.evaluator.backend
            except Exception as exc:  # reported by info(), after the version check
                self.error = f"{type(exc).__name__}: {exc}"
        return self.info()

    def info(self) -> dict:
        """Who this worker is: checked by the driver before any work is sent."""
        import hcce

        out = {
            "version": hcce.__version__,
            "node": socket.gethostname(),
            "pid": os.getpid(),
            "threads": os.environ.get("HCCE_THREADS"),
            "env_applied": self.env_applied,
            "brain": self.brain,
            "error": self.error,
        }
        if "jax" in sys.modules:
            import jax

            out["jax"] = jax.__version__
            out["devices"] = [str(d) for d in jax.devices()]
        if self.error is None and self.evaluator is not None:
            from hcce.brain.build_class import build_class

            out["build"] = build_class(self.brain)
            out["chunk_size"] = self.evaluator.chunk_size()  # from the worker's own device
        return out

    def evaluate(
        self, chunk: Mapping[str, np.ndarray], key_data: np.ndarray, impl: str | None
    ) -> dict:
        if self.error is not None or self.evaluator is None:
            raise RuntimeError(self.error or "the evaluator was not started")
        out = self.evaluator(chunk, decode_key(key_data, impl))
        return {t: {m: np.asarray(v) for m, v in ms.items()} for t, ms in out.items()}

    def pid(self) -> dict:
        """The process, up (answers as soon as the actor exists)."""
        return {"pid": os.getpid(), "node": socket.gethostname()}
