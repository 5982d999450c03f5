"""XLA flags that must be set before JAX is first imported (docs/model.md §10).

XLA:CPU runs one computation on one core unless the host is split into several devices, so
the CLI (and the test suite) call :func:`configure_host_devices` before importing ``jax``.
"""

from __future__ import annotations

import os
import sys

from hcce.errors import HcceError

_FLAG = "--xla_force_host_platform_device_count"


def configure_host_devices(count: int) -> None:
    """Ask XLA:CPU for ``count`` host devices; a no-op once JAX is imported.

    An explicit device-count flag already in ``XLA_FLAGS`` wins: the user chose it.
    """
    if count < 1:
        raise HcceError(f"host device count must be >= 1, got {count}")
    if "jax" in sys.modules:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if _FLAG in flags:
        return
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()


CACHE_ENV = "HCCE_JAX_CACHE"


def default_compilation_cache() -> str | None:
    """Where the CLI keeps compiled XLA executables: ``HCCE_JAX_CACHE`` (``off`` for none),
    else ``$XDG_CACHE_HOME/hcce/jax/<ISA>`` (``~/.cache`` by default). One folder per
    instruction set XLA compiles for, so a home shared by an AVX2-only and an AVX-512
    machine never loads the other's code."""
    given = os.environ.get(CACHE_ENV, "")
    if given.lower() in ("off", "0", "none"):
        return None
    if given:
        return given
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "hcce", "jax", xla_isa())


def configure_cli_compilation_cache() -> None:
    """The persistent compile cache for a CLI process, set through JAX's environment
    variables before JAX is imported (so ``hcce list`` does not import it); a cache the user
    chose (``JAX_COMPILATION_CACHE_DIR``) wins. Saves the ~30 s a command would spend
    compiling the same rollout again."""
    if "jax" in sys.modules or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    path = default_compilation_cache()
    if path is None:
        return
    os.environ["JAX_COMPILATION_CACHE_DIR"] = path
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


def configure_compilation_cache(path: str) -> None:
    """Persist compiled XLA executables under ``path`` (saves JAX compile time across runs)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


# XLA:CPU's names of the instruction sets it compiles for, widest first, and the /proc/cpuinfo
# feature that says the host has each.
_XLA_ISAS = (("AVX512", "avx512f"), ("AVX2", "avx2"), ("AVX", "avx"), ("SSE4_2", "sse4_2"))


def xla_isa(cpu_flags: frozenset[str] | None = None, xla_flags: str | None = None) -> str:
    """The instruction set XLA:CPU compiles for: the host's widest, or the cap that
    ``--xla_cpu_max_isa`` in ``XLA_FLAGS`` sets ("unknown" off x86)."""
    from hcce.host import cpu_flags as host_flags

    flags = host_flags() if cpu_flags is None else cpu_flags
    host = next((name for name, need in _XLA_ISAS if need in flags), "unknown")
    text = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    for word in text.split():
        if word.startswith("--xla_cpu_max_isa="):
            cap = word.split("=", 1)[1].upper()
            names = [name for name, _ in _XLA_ISAS]
            if cap in names and host in names and names.index(cap) > names.index(host):
                return cap
    return host
