"""What the host CPU is: its feature flags (which kernel builds it runs, which instruction set
XLA:CPU compiles for) and its model name (recorded beside a result, never compared)."""

from __future__ import annotations

import functools
import platform
from pathlib import Path


@functools.cache
def _cpuinfo() -> tuple[str, ...]:
    try:
        return tuple(Path("/proc/cpuinfo").read_text().splitlines())
    except OSError:
        return ()


def cpu_flags() -> frozenset[str]:
    """The CPU's feature names as /proc/cpuinfo gives them (empty where it is missing)."""
    for line in _cpuinfo():
        if line.startswith(("flags", "Features")):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def cpu_vendor() -> str | None:
    """The CPU's vendor as /proc/cpuinfo names it (``AuthenticAMD``, ``GenuineIntel``), None
    where it is missing (e.g. AArch64). Chooses between code paths that compute the same
    numbers at different speeds, never a number."""
    for line in _cpuinfo():
        if line.startswith("vendor_id"):
            return line.split(":", 1)[1].strip()
    return None


def cpu_model() -> str | None:
    for line in _cpuinfo():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or None
