"""Compile, cache and register the C++ brain-step kernel (``brain_step.cc``).

The library is built once per (source, flags, jaxlib version) into ``$HCCE_CACHE_DIR`` (default
``~/.cache/hcce``), written to a temporary name and renamed, so concurrent processes (test
workers, Ray actors) never load a half-written file. ``-march=native``: the cache key includes
the machine's CPU flags, and results are bit-identical per instruction set (DESIGN §8).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

import jax
import jaxlib

TARGET = "hcce_brain_step"
# Compiled with -ffast-math but linked without it: GCC < 13 links crtfastmath.o into a shared
# library built with -ffast-math, whose constructor turns on flush-to-zero for the whole
# process on load -- silently changing float semantics for NumPy, JAX and everything else.
COMPILE_FLAGS = (
    "-O3",
    "-march=native",
    "-ffast-math",
    "-fopenmp",
    "-fPIC",
    "-std=c++17",
    "-Wno-psabi",  # wide vector types in inline helpers only: no ABI is crossed
)
LINK_FLAGS = ("-shared", "-fopenmp")
FLAGS = COMPILE_FLAGS + LINK_FLAGS


class NativeUnavailable(RuntimeError):
    """The native kernel cannot be used here; the message says why."""


_state: dict[str, object] = {}


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return ""


def native_vector(cpu_flags: str) -> int:
    """Rows per kernel tile: 8 (AVX2's float32 width) where the CPU has AVX2, AVX-512 machines
    included, else 4, unless ``HCCE_VECTOR`` (4, 8 or 16) says otherwise (for benchmarks).
    Why not 16 on AVX-512: measured on an AVX-512 Xeon (docs/performance.md, session 6), a real
    stage-2 epoch ran 303,661 assembly-steps/s at 8 lanes against 274,589 at 16 (tiles only
    266,126 against 235,159): twice the tiles per chunk, and no 512-bit clock penalty."""
    env = os.environ.get("HCCE_VECTOR")
    if env:
        if env not in ("4", "8", "16"):
            raise ValueError(f"HCCE_VECTOR={env!r}: choose 4, 8 or 16")
        return int(env)
    words = set(cpu_flags.split())
    if "avx2" in words:
        return 8
    return 4


def cache_dir() -> Path:
    root = os.environ.get("HCCE_CACHE_DIR") or Path.home() / ".cache" / "hcce"
    return Path(root) / "native"


def _compile(source: Path, out: Path, compiler: str) -> None:
    include = jax.ffi.include_dir()
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    obj = tmp[:-3] + ".o"
    defines = ("-isystem", include)
    steps = (
        [compiler, *COMPILE_FLAGS, *defines, "-c", str(source), "-o", obj],
        [compiler, *LINK_FLAGS, obj, "-o", tmp],
    )
    try:
        for cmd in steps:
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
                raise NativeUnavailable(f"compiling the native kernel failed: {last}")
        os.replace(tmp, out)
    finally:
        for path in (tmp, obj):
            if os.path.exists(path):
                os.unlink(path)


def load() -> ctypes.CDLL:
    """Build (if needed), load and register the kernel; raises :class:`NativeUnavailable`."""
    if "lib" in _state:
        return _state["lib"]  # type: ignore[return-value]
    if "error" in _state:
        raise NativeUnavailable(str(_state["error"]))
    try:
        if os.environ.get("HCCE_NATIVE", "1") == "0":
            raise NativeUnavailable("disabled by HCCE_NATIVE=0")
        compiler = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
        if compiler is None:
            raise NativeUnavailable("no C++ compiler (g++) found")
        with resources.as_file(resources.files(__package__) / "brain_step.cc") as source:
            text = source.read_bytes()
            key = hashlib.sha256(
                b"\0".join(
                    [
                        text,
                        " ".join(FLAGS).encode(),
                        jaxlib.__version__.encode(),
                        _cpu_flags().encode(),
                    ]
                )
            ).hexdigest()[:16]
            path = cache_dir() / f"hcce_brain_{key}.so"
            if not path.exists():
                _compile(source, path, compiler)
        lib = ctypes.cdll.LoadLibrary(str(path))
        jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(lib.HcceBrainStep), platform="cpu")
    except (NativeUnavailable, OSError) as exc:
        _state["error"] = exc if isinstance(exc, NativeUnavailable) else f"{exc}"
        raise NativeUnavailable(str(_state["error"])) from None
    _state["lib"] = lib
    return lib


def vector_width() -> int:
    """Rows per tile for the kernel (:func:`native_vector`)."""
    return native_vector(_cpu_flags())


def available() -> tuple[bool, str]:
    """Whether the native kernel can run on this machine, and if not, why."""
    try:
        load()
    except NativeUnavailable as exc:
        return False, str(exc)
    return True, "native kernel loaded"
