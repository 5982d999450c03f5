"""Compile, cache and register the C++ kernels (``brain_step.cc``: the brain step, and a
whole closed loop in one call; ``env_step.cc``: the read-out, world step and measures of one
step, shared through ``env_world.h``; ``pack.cc``: the brain's buffers packed, one agent a
call), one build per instruction-set level, in one library.

A *build* is the kernel compiled for one named ISA level (``x86-64-v3``: AVX2 + FMA;
``x86-64-v4``: AVX-512) with generic tuning, never ``-march=native``: one level's build is the
same program on every CPU that runs it, Intel or AMD. The flags leave the compiler no choice
that changes a result: no ``-ffast-math`` (no reassociation, no reciprocal approximations) and
``-ffp-contract=off`` (no multiply-add fused behind the code's back; the kernel writes each
FMA it means). Every operation is an IEEE-754 operation in the order the source gives, so the
kernel's numbers do not depend on the level, the lane width or the compiler (docs/builds.md
says what is promised and how the tests check it).

Each build is compiled once per (source, flags, jaxlib version) into ``$HCCE_CACHE_DIR``
(default ``~/.cache/hcce``), written to a temporary name and renamed, so concurrent processes
(test workers, Ray actors) never load a half-written file, and registered as its own FFI target.
The default build is the widest level this CPU runs (``HCCE_ISA`` picks another).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from contextlib import ExitStack
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import jax
import jaxlib

from hcce.errors import HcceError
from hcce.host import cpu_flags, cpu_vendor

# What each level needs, as /proc/cpuinfo names the features (``abm`` is LZCNT). The OS must
# also save the wide registers (``xsave``/``osxsave``), which the kernel's own flags imply.
_V3 = frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"})
_V4 = _V3 | {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"}
# Narrowest first. Below x86-64-v3 there is no hardware FMA: the pure-JAX step runs there.
X86_LEVELS = {"x86-64-v3": _V3, "x86-64-v4": _V4}
ARM_LEVELS = {"armv8-a": frozenset()}  # FMA is part of the base AArch64 instruction set

BASE_FLAGS = (
    "-O3",
    "-mtune=generic",
    "-fno-math-errno",
    "-fno-trapping-math",
    "-ffp-contract=off",
    "-fopenmp",
    "-fPIC",
    "-std=c++17",
    "-Wno-psabi",  # wide vector types in inline helpers only: no ABI is crossed
)
LINK_FLAGS = ("-shared", "-fopenmp")
TARGET_PREFIX = "hcce_brain_step"
SOURCES = ("brain_step.cc", "env_step.cc", "pack.cc")
HEADERS = ("env_world.h",)  # included by the sources: part of what a build's digest covers
ENV_SUFFIX = "_env"  # the env step's FFI target: the build's target name and this
LOOP_SUFFIX = "_loop"  # the whole closed loop's (brain and env steps, many steps a call)
PACK_SUFFIX = "_pack"  # the packing of one agent's buffers (hcce.neural.native.step)


class NativeUnavailable(HcceError, RuntimeError):
    """The native kernel cannot be used here; the message says why."""


@dataclass(frozen=True)
class Build:
    """One compiled variant of the kernel: its ISA level and any extra preprocessor defines
    (``HCCE_TEST_REORDER``: the deliberately broken variant the tests must catch)."""

    isa: str
    defines: tuple[str, ...] = ()

    @property
    def compile_flags(self) -> tuple[str, ...]:
        return (f"-march={self.isa}", *BASE_FLAGS, *(f"-D{d}" for d in self.defines))

    @property
    def target(self) -> str:
        """The FFI target name this build is registered under."""
        tags = [self.isa, *self.defines]
        return "_".join([TARGET_PREFIX, *(t.replace("-", "_").lower() for t in tags)])


def _levels(machine: str) -> dict[str, frozenset]:
    if machine in ("x86_64", "AMD64", "amd64"):
        return X86_LEVELS
    if machine in ("aarch64", "arm64"):
        return ARM_LEVELS
    return {}


def runnable_isas(flags: frozenset[str] | None = None, machine: str | None = None) -> tuple:
    """The ISA levels this CPU can execute, narrowest first (empty: no kernel here)."""
    flags = cpu_flags() if flags is None else flags
    levels = _levels(machine or platform.machine())
    return tuple(name for name, need in levels.items() if need <= flags)


def default_isa() -> str:
    """``HCCE_ISA`` if set (it must be a level this CPU runs), else the widest it runs."""
    runnable = runnable_isas()
    if not runnable:
        need = ", ".join(sorted(_V3 - cpu_flags())) if _levels(platform.machine()) else ""
        why = f"this CPU lacks {need}" if need else f"no kernel build for {platform.machine()}"
        raise NativeUnavailable(f"the native kernel needs x86-64-v3 (AVX2 and FMA): {why}")
    chosen = os.environ.get("HCCE_ISA")
    if chosen:
        if chosen not in runnable:
            raise NativeUnavailable(f"HCCE_ISA={chosen!r}: this CPU runs {', '.join(runnable)}")
        return chosen
    return runnable[-1]


def vector_width() -> int:
    """Rows per kernel tile: 8 (a 256-bit vector of float32), AVX-512 machines included,
    unless ``HCCE_VECTOR`` (4, 8 or 16) says otherwise (tests and benchmarks). Why not 16 on
    AVX-512: measured on an AVX-512 Xeon (docs/performance.md), a real stage-2 epoch ran
    303,661 assembly-steps/s at 8 lanes against 274,589 at 16: twice the tiles per chunk, and
    no 512-bit clock penalty; on an AMD Zen 5 (full-width 512-bit units) 16 lanes were slower
    too (0.94x on a real epoch, 0.79x on random genomes). The lane width changes speed, never
    a number."""
    env = os.environ.get("HCCE_VECTOR")
    if env:
        if env not in ("4", "8", "16"):
            raise HcceError(f"HCCE_VECTOR={env!r}: choose 4, 8 or 16")
        return int(env)
    return 8


def hardware_gather() -> bool:
    """Whether the tile path reads a vector slot's presynaptic values with the gather
    instruction (AVX-512 builds; an AVX2 build always uses scalar loads) or with scalar loads:
    ``HCCE_GATHER`` (``instruction`` or ``loads``), else the instruction on every CPU but
    AMD's. Measured (docs/performance.md): the instruction 7% faster on an AVX-512 Xeon, and
    slower on every AMD core measured (on a Zen 5, AVX-512, the tile path ~1.3x faster with
    scalar loads). The same values are loaded either way: speed only, never a number."""
    env = os.environ.get("HCCE_GATHER")
    if env:
        if env not in ("instruction", "loads"):
            raise HcceError(f"HCCE_GATHER={env!r}: choose instruction or loads")
        return env == "instruction"
    return cpu_vendor() != "AuthenticAMD"


def gather_mode(build: Build | None = None) -> str:
    """How ``build``'s tile path (default: this process's build) reads presynaptic values on
    this host: ``instruction`` or ``loads`` (:func:`hardware_gather`)."""
    build = build or default_build()
    return "instruction" if build.isa == "x86-64-v4" and hardware_gather() else "loads"


def cache_dir() -> Path:
    root = os.environ.get("HCCE_CACHE_DIR") or Path.home() / ".cache" / "hcce"
    return Path(root) / "native"


def compiler() -> str:
    found = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if found is None:
        raise NativeUnavailable("no C++ compiler (g++) found")
    return found


@functools.cache
def compiler_version(cxx: str) -> str:
    """The compiler's first ``--version`` line (part of a run's build class)."""
    try:
        out = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False)
    except OSError:
        return "unknown"
    return (out.stdout.strip().splitlines() or ["unknown"])[0]


def compiler_error(stderr: str) -> str:
    """The line of a compiler's or linker's output that names the problem: its first
    ``error:`` line (gcc and clang end with context lines, a caret or "N errors generated"),
    else its last line."""
    lines = [line.strip() for line in stderr.strip().splitlines() if line.strip()]
    first = next((line for line in lines if "error:" in line or "error :" in line), None)
    return first or (lines[-1] if lines else "(no output)")


def _compile(sources: list[Path], out: Path, cxx: str, build: Build) -> None:
    include = jax.ffi.include_dir()
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    objs = [f"{tmp[:-3]}.{i}.o" for i in range(len(sources))]
    steps = [
        [cxx, *build.compile_flags, "-isystem", include, "-c", str(source), "-o", obj]
        for source, obj in zip(sources, objs, strict=True)
    ]
    steps.append([cxx, *LINK_FLAGS, *objs, "-o", tmp])
    try:
        for cmd in steps:
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                raise NativeUnavailable(
                    f"compiling the native kernel failed: {compiler_error(proc.stderr)}"
                )
        os.replace(tmp, out)
    finally:
        for path in (tmp, *objs):
            if os.path.exists(path):
                os.unlink(path)


_loaded: dict[Build, str] = {}
_failed: dict[Build, str] = {}


def default_build() -> Build:
    """The build this process uses unless told otherwise (:func:`default_isa`)."""
    if os.environ.get("HCCE_NATIVE", "1") == "0":
        raise NativeUnavailable("disabled by HCCE_NATIVE=0")
    return Build(default_isa())


def load(build: Build | None = None) -> str:
    """Build (if needed), load and register one kernel build (default: :func:`default_build`);
    returns its brain step's FFI target name (its env step's and closed loop's are that and
    :data:`ENV_SUFFIX`, :data:`LOOP_SUFFIX`).
    Raises :class:`NativeUnavailable` saying why not."""
    build = build or default_build()
    if build in _loaded:
        return _loaded[build]
    if build in _failed:
        raise NativeUnavailable(_failed[build])
    try:
        if build.isa not in runnable_isas():
            raise NativeUnavailable(f"this CPU cannot run the {build.isa} build")
        cxx = compiler()
        with ExitStack() as stack:
            package = resources.files(__package__)
            names = (*SOURCES, *HEADERS)
            files = [stack.enter_context(resources.as_file(package / n)) for n in names]
            sources = files[: len(SOURCES)]
            flags = " ".join((*build.compile_flags, *LINK_FLAGS))
            parts = [p.read_bytes() for p in files]
            parts += [flags.encode(), jaxlib.__version__.encode(), cxx.encode()]
            digest = hashlib.sha256(b"\0".join(parts)).hexdigest()[:16]
            path = cache_dir() / f"hcce_brain_{digest}.so"
            if not path.exists():
                _compile(sources, path, cxx, build)
        lib = ctypes.cdll.LoadLibrary(str(path))
        jax.ffi.register_ffi_target(
            build.target, jax.ffi.pycapsule(lib.HcceBrainStep), platform="cpu"
        )
        jax.ffi.register_ffi_target(
            build.target + ENV_SUFFIX, jax.ffi.pycapsule(lib.HcceEnvStep), platform="cpu"
        )
        jax.ffi.register_ffi_target(
            build.target + LOOP_SUFFIX, jax.ffi.pycapsule(lib.HcceClosedLoop), platform="cpu"
        )
        jax.ffi.register_ffi_target(
            build.target + PACK_SUFFIX, jax.ffi.pycapsule(lib.HccePack), platform="cpu"
        )
    except (NativeUnavailable, OSError) as exc:
        _failed[build] = str(exc)
        raise NativeUnavailable(_failed[build]) from None
    _loaded[build] = build.target
    return build.target


def available(build: Build | None = None) -> tuple[bool, str]:
    """Whether the native kernel (that build) can run on this machine, and if not, why."""
    try:
        load(build)
    except NativeUnavailable as exc:
        return False, str(exc)
    return True, "native kernel loaded"


def describe(build: Build | None = None) -> dict:
    """The kernel build a result depends on: ISA level, default lanes, compiler and flags."""
    build = build or default_build()
    cxx = compiler()
    return {
        "isa": build.isa,
        "lanes": vector_width(),
        "compiler": compiler_version(cxx),
        "flags": " ".join(build.compile_flags),
    }
