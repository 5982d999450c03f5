"""The native CPU brain step: a C++ XLA FFI kernel, compiled on first use (docs/model.md §9–§10).

``load()`` compiles ``brain_step.cc`` (and the env step and the packer beside it) with the
machine's g++ against the XLA FFI headers that ship in jaxlib, for one named ISA level (a
:class:`Build`), caches the shared library, and registers its FFI targets. Where no compiler
is found, the CPU lacks AVX2 and FMA (or ``HCCE_NATIVE=0``), ``available()`` says why and the
pure-JAX step (``hcce.neural.network``) is used instead; both match ``hcce.neural.reference``.
"""

from hcce.neural.native.build import Build, NativeUnavailable, available, load, runnable_isas
from hcce.neural.native.step import (
    NativeParams,
    NativeState,
    TileLayout,
    native_init,
    native_motor,
    native_outputs,
    native_outputs_many,
    native_params,
    native_params_reference,
    native_params_repeated,
    native_simulate,
    native_step,
    split_native_params,
    tile_layout,
    to_native_state,
    to_network_state,
)

__all__ = [
    "Build",
    "NativeParams",
    "NativeState",
    "NativeUnavailable",
    "TileLayout",
    "available",
    "load",
    "native_init",
    "native_motor",
    "native_outputs",
    "native_outputs_many",
    "native_params",
    "native_params_reference",
    "native_params_repeated",
    "native_simulate",
    "native_step",
    "runnable_isas",
    "split_native_params",
    "tile_layout",
    "to_native_state",
    "to_network_state",
]
