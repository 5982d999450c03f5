"""A result's build class: what its numbers are bit-identical within (docs/builds.md).

Within one build class a run gives the same numbers bit for bit across resume, local and Ray
evaluation, worker counts, chunk compositions and kernel layouts. The class is the brain
step (native kernel or pure JAX), the kernel's build (ISA level, lanes, compiler, flags),
the instruction set XLA:CPU compiles the rest of the step for, the host-device and thread
layout, and the jax/jaxlib versions. The CPU model is recorded beside it, not compared: two
CPUs of one class give the same numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import metadata

from hcce.host import cpu_model
from hcce.neural import native
from hcce.neural.native.step import default_threads
from hcce.xla_setup import xla_isa

NOT_COMPARED = ("cpu",)
UNKNOWN = "build unknown"


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def build_class(brain: str) -> dict:
    """This process's build class for the brain step ``brain`` (``native`` or ``jax``)."""
    import jax

    out: dict = {"brain": brain}
    if brain == "native":
        out["kernel"] = native.build.describe()
    out |= {
        "xla_isa": xla_isa(),
        "host_devices": jax.local_device_count(),
        "kernel_threads": default_threads(),
        "jax": _version("jax"),
        "jaxlib": _version("jaxlib"),
        "cpu": cpu_model(),
    }
    return out


def _flat(record: Mapping, prefix: str = "") -> dict:
    out = {}
    for key, value in record.items():
        if isinstance(value, Mapping):
            out |= _flat(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def differences(recorded: Mapping | None, current: Mapping) -> list[str]:
    """What differs between two build classes, one ``key: old -> new`` each (the CPU model
    aside); ``recorded`` None (an older record without one) gives ``[]``."""
    if recorded is None:
        return []
    old, new = _flat(recorded), _flat(current)
    keys = [k for k in dict.fromkeys([*old, *new]) if k.split(".")[0] not in NOT_COMPARED]
    return [f"{k}: {old.get(k)} -> {new.get(k)}" for k in keys if old.get(k) != new.get(k)]


def describe(record: Mapping | None) -> str:
    """One line for people: ``native x86-64-v3 kernel (8 lanes, g++ 12.2.0), XLA AVX2, ...``."""
    if not record:
        return UNKNOWN
    parts = []
    kernel = record.get("kernel")
    if record.get("brain") == "native" and kernel:
        parts.append(f"native {kernel.get('isa')} kernel ({kernel.get('lanes')} lanes, "
                     f"{kernel.get('compiler')})")  # fmt: skip
    else:
        parts.append(f"{record.get('brain')} brain step")
    parts += [
        f"XLA {record.get('xla_isa')}",
        f"{record.get('host_devices')} host devices x {record.get('kernel_threads')} threads",
        f"jax {record.get('jax')}",
    ]
    if record.get("cpu"):
        parts.append(f"on {record['cpu']}")
    return ", ".join(parts)
