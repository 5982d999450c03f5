"""The closed loop: B assemblies' brains driving B robots through whole lifetimes, one jitted
``lax.scan`` of 2·T·M steps (docs/model.md §3–§5, §10).

Per step t: the brain reads the observation of step t and takes one network step; the motor
agent's new excitatory activations give the wheel speeds; the world applies them and returns
step t's events (``info``) and the observation of step t+1. Measures are reduced on the fly
(``Reducer``: init / update / finalize, one assembly, ``vmap``-ed), so memory does not grow
with steps; ``trace=True`` also returns the whole per-step record, for replay and figures.
The activations the reducer sees with step t's events are the ones the brain computed from
step t's observation (a(t+1)).

Strategy schedules, keys and lesion masks are traced inputs with a leading B axis, so tasks,
reversals and lesions batch together without recompiling.

:func:`run_lifetimes` splits the batch evenly over the local devices (on a CPU, the XLA host
devices: one per core), each running its own scan with its own share of the kernel threads:
every part of a step (brain, world, measures) then runs on both cores, with no barrier between
them. Assemblies are independent and keep their lifetime keys, so the results are those of one
device.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from hcce.brain.backend import brain_ops, read_out
from hcce.neural.native.step import default_threads
from hcce.neural.params import NetworkParams, params_rows, repeat_rows
from hcce.world.config import WorldConfig
from hcce.world.env import observation_noise, reset_batch, step_batch_noisy
from hcce.world.protocol import EnvParams, step_key

# The per-step fields a full trace keeps (besides the recorded agents' activations).
TRACE_FIELDS = (
    "pos",
    "heading",
    "bump",
    "reward",
    "phase",
    "cue_side",
    "correct_side",
    "choice",
    "pair",
    "k",
    "progress",
)


@dataclass(frozen=True)
class Reducer:
    """On-the-fly reduction of one assembly's lifetime (all three run under ``vmap``)."""

    init: Callable[[], Any]  # -> accumulator pytree
    update: Callable[[Any, dict, dict], Any]  # (acc, info, activations) -> acc
    finalize: Callable[[Any], dict]  # acc -> {name: value}


@dataclass(frozen=True)
class RolloutConfig:
    """Static part of a rollout (hashable): world, brain backend, agents to record."""

    world: WorldConfig
    backend: str = "jax"
    record: tuple[str, ...] = ()
    threads: int | None = None  # native kernel threads (None: one per available core)
    groups: bool = True  # the native kernel's group path (same numbers; off to measure it)
    # the native kernel's tile path by the gather instruction (None: this host's choice,
    # hcce.neural.native.build.hardware_gather; the same numbers either way)
    gather: bool | None = None
    # Assemblies per scan (per device): None = NATIVE_SUB_BATCH on the native kernel with one
    # thread and the XLA env step, else the whole batch; 0 = the whole batch. See
    # :func:`sub_batch_size`.
    sub_batch: int | None = None
    # Benchmarks only (`hcce bench` times a step with parts left out to show where the time
    # goes): "brain" (the network keeps its first state), "world" (the robots stand still,
    # every step sees the first step's events), "measures" (no reducer update). Results are
    # then meaningless; the record returned is the final carry, so nothing is dead code.
    ablate: tuple[str, ...] = ()
    # The step outside the brain (read-out, world, measures): "xla", the JAX code compiled as
    # the rest of the scan; or "native", C++ in the kernel library, a whole scan in one call
    # (hcce.brain.native_env: its own last bits, so its own trajectories). "native" needs the
    # native brain and a reducer; an ablated rollout runs the XLA step.
    env: str = "xla"

    def __post_init__(self) -> None:
        if self.env not in ("xla", "native"):
            raise ValueError(f"RolloutConfig.env must be 'xla' or 'native', got {self.env!r}")
        if self.env == "native" and self.backend != "native":
            raise ValueError("RolloutConfig.env='native' needs the native brain backend")


# On a CPU a step's working set (the kernel's packed slots, about 40 KB an assembly for the
# stage-2 model) should stay in a core's L2 from one step to the next: measured on one pinned
# core of the AVX-512 Xeon (docs/performance.md, 2026-12-17, 0efba3d), an assembly-step took
# 4.5 / 4.2 / 4.4 / 5.1 / 5.7 / 5.6 us at 8 / 16 / 24 / 32 / 64 / 128 assemblies per scan.
# Re-measured 2026-12-22 on the AMD EPYC, the whole closed loop on a real stage-2 epoch's
# assemblies, two devices of one thread: 166k / 147k / 103k assembly-steps/s in scans of
# 16 / 32 / 64. Results do not depend on the size (hcce.neural.ordered).
# A multiple of the kernel's vector width, so its groups (and group-path choices) are unchanged.
NATIVE_SUB_BATCH = 16


def sub_batch_size(config: RolloutConfig, batch: int, groups: int, trace: bool) -> int:
    """How many assemblies each scan of a ``batch`` (on one device) runs; the batch's scans
    run one after the other (``lax.map``). The whole batch where the size does not divide it,
    would split a key group unevenly, or where a trace is asked for (replays are small)."""
    size = config.sub_batch
    if size is None and config.env == "native" and not config.ablate:
        # The native closed loop runs each group of V assemblies through the whole lifetime
        # on its own (its state stays in the core's caches), so one call takes the batch:
        # random genomes, B = 64, one thread, 240k assembly-steps/s against 222k in scans of
        # 16 (docs/performance.md, 2026-12-24).
        size = 0
    elif size is None and config.backend == "native":
        # One kernel thread per device (as run_lifetimes splits a batch): L2-sized scans. A
        # threaded kernel call wants many groups per call instead (one device, two threads,
        # B = 64: 199k assembly-steps/s as one scan, 161k as scans of 32).
        size = NATIVE_SUB_BATCH if (config.threads or default_threads()) == 1 else 0
    size = size or 0
    per_group = batch // groups
    if trace or size <= 0 or size >= batch or batch % size:
        return batch
    if per_group % size and size % per_group:
        return batch
    return size


def lifetimes(
    params: NetworkParams,
    keys: jax.Array,
    schedule: jax.Array,
    lesion: jax.Array,
    config: RolloutConfig,
    reducer: Reducer | None = None,
    trace: bool = False,
):
    """Run one lifetime for each of B assemblies.

    ``keys [G]`` lifetime keys, one per group of ``B / G`` consecutive assemblies (``G = B``:
    one key each; ``G = 1``: common random numbers for all). Robots sharing a key share their
    noise, which the world then draws once per group instead of once per robot.
    ``schedule [B, 2T]`` strategy per pair; ``lesion [B, n_agents]`` (1 = silenced).
    ``params`` holds B rows, or K rows for a batch that repeats them (K divides B; row
    ``r·K + i`` is assembly ``i``): an evaluation's assemblies over its tasks and lifetimes,
    whose brains are then prepared once each (:func:`repeat_rows` gives the B rows).
    Returns ``(reduced, record)``: the reducer's output per assembly (or None) and, with
    ``trace``, the per-step fields ``[steps, B, ...]`` and activations (else None).
    The batch runs as scans of :func:`sub_batch_size` assemblies, one after the other.
    """
    batch, groups = schedule.shape[0], keys.shape[0]
    if batch % groups:
        raise ValueError(f"{groups} lifetime keys cannot split a batch of {batch} assemblies")
    if batch % params_rows(params):
        raise ValueError(f"{params_rows(params)} assemblies cannot repeat over a batch of {batch}")
    size = sub_batch_size(config, batch, groups, trace)
    if size == batch or reducer is None:
        return _lifetimes(params, keys, schedule, lesion, config, reducer, trace)
    n, per_group = batch // size, batch // groups
    # The brains prepared once for the whole batch (each repeated row once), then handed to
    # the scans batch by batch: the same buffers as each scan preparing its own rows. Where
    # the backend cannot split them (pieces None) each scan prepares its own and XLA drops
    # this unused whole-batch packing.
    prepared = _prepare(params, batch, config)
    pieces = _ops(config).split_prepared(prepared, n)
    params = repeat_rows(params, batch // params_rows(params))
    # Each scan's keys: the one of the key group it lies in, or the whole groups it holds.
    if per_group % size == 0:
        sub_keys = keys[np.arange(n) * size // per_group][:, None]
    else:
        sub_keys = keys.reshape(n, size // per_group, *keys.shape[1:])
    split = lambda x: x.reshape(n, size, *x.shape[1:])  # noqa: E731

    def one(args):
        p, pre, k, sched, les = args
        reduced, carry = _lifetimes(p, k, sched, les, config, reducer, False, pre)
        return (reduced, carry) if config.ablate else (reduced, None)

    split_params = jax.tree.map(split, params)
    out = jax.lax.map(one, (split_params, pieces, sub_keys, split(schedule), split(lesion)))
    return jax.tree.map(lambda x: x.reshape(batch, *x.shape[2:]), out)


def _ops(config: RolloutConfig):
    """The brain backend's functions as ``config`` sets them (threads, group path, gather)."""
    return brain_ops(config.backend, config.threads, config.groups, config.gather)


def _prepare(params, batch: int, config: RolloutConfig):
    """The brains of a batch of ``batch`` rows from ``params`` (B rows, or K repeated):
    repeated rows (an evaluation's tasks and lifetimes) prepared once each, since the native
    backend's packing is a tenth of an evaluation's work (docs/performance.md, 2026-12-24)."""
    ops = _ops(config)
    reps = batch // params_rows(params)
    return ops.prepare(params) if reps == 1 else ops.prepare_repeated(params, reps)


def _lifetimes(params, keys, schedule, lesion, config, reducer, trace, prepared=None):
    """:func:`lifetimes` as one scan over the whole batch (``prepared``: its brains, if the
    caller prepared them)."""
    ops = _ops(config)
    world = config.world
    env_params = EnvParams(schedule=schedule)
    batch, groups = schedule.shape[0], keys.shape[0]
    if prepared is None:
        prepared = _prepare(params, batch, config)
    params = repeat_rows(params, batch // params_rows(params))
    split = lambda tree: jax.tree.map(lambda x: x.reshape(groups, -1, *x.shape[1:]), tree)  # noqa: E731
    merge = lambda tree: jax.tree.map(lambda x: x.reshape(batch, *x.shape[2:]), tree)  # noqa: E731
    grouped = split(env_params)
    obs, env = merge(jax.vmap(lambda k, p: reset_batch(k, p, world))(keys, grouped))
    brain = ops.init(prepared, params)
    acc = jax.vmap(lambda _: reducer.init())(schedule) if reducer else None

    steps = jnp.arange(world.lifetime_steps)
    # The whole lifetime's sensor noise, drawn before the scan in one batched call per group
    # (the same numbers as drawing it step by step from step_key: XLA:CPU runs each threefry
    # draw as a small loop, which cost more than the rest of the world step).
    noise = jax.vmap(lambda k: jax.vmap(lambda t: observation_noise(step_key(k, t), world))(steps))(
        keys
    ).swapaxes(0, 1)  # [steps, G, 24]

    def world_step(env, action, noise_t):
        def one_group(n, env, action, p):
            return step_batch_noisy(n, env, action, p, world)

        out = jax.vmap(one_group)(noise_t, split(env), split(action), grouped)
        return merge(out)

    skip = set(config.ablate)
    if config.env == "native" and reducer is not None and not skip:
        return _native_env_scan(
            ops, prepared, brain, env, acc, obs, noise, lesion, schedule, config, reducer, trace
        )
    if "world" in skip:  # every step sees the events of a first step taken standing still
        still = jnp.zeros((batch, 2), jnp.float32)
        _, _, _, _, info_0 = world_step(env, still, noise[0])

    def body(carry, noise_t):
        env, brain, acc, obs = carry
        if "brain" not in skip:
            brain = ops.step(prepared, brain, obs, lesion)
        action, acts = read_out(ops, prepared, brain, lesion, config.record)
        if "world" in skip:
            info = info_0
            obs = obs + 0 * action.sum()  # keep the read-out on the step's path
        else:
            obs, env, _, _, info = world_step(env, action, noise_t)
        if reducer and "measures" not in skip:
            acc = jax.vmap(reducer.update)(acc, info, acts)
        out = ({f: info[f] for f in TRACE_FIELDS}, acts) if trace else None
        return (env, brain, acc, obs), out

    (env, brain, acc, obs), record = jax.lax.scan(body, (env, brain, acc, obs), noise)
    reduced = jax.vmap(reducer.finalize)(acc) if reducer else None
    if skip:
        record = (env, brain, obs)  # an ablated loop's work, kept from dead-code elimination
    return reduced, record


def _native_env_scan(
    ops, prepared, brain, env, acc, obs, noise, lesion, schedule, config, reducer, trace
):
    """The lifetime with the step outside the brain native (hcce.brain.native_env): one call
    for the whole scan, or, for a trace, a scan of a brain call and an env call a step (the
    same numbers bit for bit)."""
    from hcce.brain import native_env

    consts = native_env.env_constants(config.world, prepared.spec, prepared.layout, acc.config)
    packed = (*native_env.pack_env(env), *native_env.pack_acc(acc))

    def body(carry, noise_t):  # a trace: one call a step, recording each
        brain, packed, obs = carry
        brain = ops.step(prepared, brain, obs, lesion)
        packed, obs, record = native_env.env_step(
            consts, brain.acts, lesion, schedule, noise_t, packed
        )
        acts = ops.excitatory_many(prepared, brain, config.record)
        return (brain, packed, obs), (native_env.trace_fields(record), acts)

    if trace:
        (_, packed, _), record = jax.lax.scan(body, (brain, packed, obs), noise)
    else:  # the whole lifetime in one call
        threads = config.threads or default_threads()
        _, packed = native_env.closed_loop(
            consts,
            prepared,
            brain,
            lesion,
            schedule,
            noise,
            obs,
            packed,
            threads,
            gather=config.gather,
        )
        record = None
    acc = native_env.unpack_acc(*packed[2:], acc)
    return jax.vmap(reducer.finalize)(acc), record


@partial(jax.jit, static_argnames=("config", "reducer", "trace"))
def lifetimes_jit(params, keys, schedule, lesion, config, reducer=None, trace=False):
    """:func:`lifetimes`, compiled once per (shapes, config, reducer, trace)."""
    return lifetimes(params, keys, schedule, lesion, config, reducer, trace)


def split_devices(batch: int, groups: int, devices: int | None = None) -> int:
    """How many local devices a batch of ``batch`` assemblies in ``groups`` key groups can be
    split over evenly (1: run on one device)."""
    n = jax.local_device_count() if devices is None else devices
    while n > 1:
        if batch % n == 0 and (groups == 1 or groups % n == 0):
            return n
        n -= 1
    return 1


def device_threads(config: RolloutConfig, devices: int) -> int:
    """Kernel threads for each of ``devices`` devices: ``config.threads`` if set, else the
    process's (``HCCE_THREADS``, a Ray actor's CPUs, or its cores) shared out, at least one."""
    return config.threads or max(1, default_threads() // devices)


@functools.lru_cache(maxsize=32)
def _sharded(
    config: RolloutConfig, reducer, trace: bool, n: int, split_keys: bool, whole_params: bool
):
    mesh = Mesh(jax.local_devices()[:n], ("d",))
    local = replace(config, threads=device_threads(config, n))

    def run(params, keys, schedule, lesion):
        return lifetimes(params, keys, schedule, lesion, local, reducer, trace)

    batch = P("d")
    fn = jax.shard_map(
        run,
        mesh=mesh,
        # whole_params: every device gets the K repeated rows (its share holds whole repeats)
        in_specs=(P() if whole_params else batch, batch if split_keys else P(), batch, batch),
        # the trace is [steps, B, ...]; an ablated loop's final carry [B, ...]
        out_specs=(batch, batch if config.ablate else P(None, "d")),
        check_vma=False,
    )
    return jax.jit(fn)


def run_lifetimes(
    params: NetworkParams,
    keys: jax.Array,
    schedule: jax.Array,
    lesion: jax.Array,
    config: RolloutConfig,
    reducer: Reducer | None = None,
    trace: bool = False,
    devices: int | None = None,
):
    """:func:`lifetimes` (same arguments and results), the batch split over ``devices`` local
    devices (default: all that split it evenly; see :func:`split_devices`)."""
    batch, k = schedule.shape[0], params_rows(params)
    n = split_devices(batch, keys.shape[0], devices)
    if n == 1:
        return lifetimes_jit(params, keys, schedule, lesion, config, reducer, trace)
    whole = k < batch and (batch // n) % k == 0
    if k < batch and not whole:  # a device's share would cut a repeat: give it its rows
        params = repeat_rows(params, batch // k)
    fn = _sharded(config, reducer, trace, n, keys.shape[0] > 1, whole)
    return fn(params, keys, jnp.asarray(schedule), jnp.asarray(lesion))


def compiled_bytes(params, keys, schedule, lesion, config: RolloutConfig, reducer=None) -> int:
    """Device memory one :func:`lifetimes_jit` call on these shapes needs: its arguments,
    results and temporaries, from XLA's memory analysis of the compiled program (compiles
    once; nothing runs)."""
    compiled = lifetimes_jit.lower(params, keys, schedule, lesion, config, reducer).compile()
    m = compiled.memory_analysis()
    used = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
    return int(used - m.alias_size_in_bytes)


def device_memory_budget(fraction: float = 0.5, device=None) -> int | None:
    """``fraction`` of an accelerator's memory (``memory_stats()["bytes_limit"]``), or None on
    a CPU, where XLA reports none: there a chunk is sized for the cache, not for memory."""
    device = device or jax.local_devices()[0]
    stats = device.memory_stats() if device.platform != "cpu" else None
    limit = (stats or {}).get("bytes_limit")
    return int(limit * fraction) if limit else None


def chunk_for_memory(chunk: int, bytes_at: Callable[[int], int], budget: int, cap: int) -> int:
    """The largest multiple of ``chunk`` assemblies whose rollout fits ``budget`` bytes, at
    least ``chunk``, at most ``cap`` rounded up to a multiple of ``chunk``. A rollout's memory
    is affine in its batch (per-assembly state and carries, plus a fixed part): ``bytes_at``
    is measured at ``chunk`` and ``2 chunk``, and the line through them extrapolated."""
    one, two = bytes_at(chunk), bytes_at(2 * chunk)
    per_chunk = max(two - one, 1)
    fits = 1 + max(0, (budget - one) // per_chunk)
    most = max(1, -(-cap // chunk))
    return chunk * int(min(fits, most))
