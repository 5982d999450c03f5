"""XLA flags that must be set before JAX is first imported (DESIGN §10).

XLA:CPU runs one computation on one core unless the host is split into several devices, so
the CLI (and the test suite) call :func:`configure_host_devices` before importing ``jax``.
"""

from __future__ import annotations

import os
import sys

_FLAG = "--xla_force_host_platform_device_count"


def configure_host_devices(count: int) -> None:
    """Ask XLA:CPU for ``count`` host devices; a no-op once JAX is imported.

    An explicit device-count flag already in ``XLA_FLAGS`` wins: the user chose it.
    """
    if count < 1:
        raise ValueError(f"host device count must be >= 1, got {count}")
    if "jax" in sys.modules:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if _FLAG in flags:
        return
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()


def configure_compilation_cache(path: str) -> None:
    """Persist compiled XLA executables under ``path`` (saves JAX compile time across runs)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
