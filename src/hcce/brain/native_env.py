"""The closed loop's work outside the brain in native code (``env_world.h``).

A step of :func:`hcce.brain.rollout.lifetimes` on XLA:CPU runs the motor read-out, the world
step (docs/model.md §4) and the measures' update (§5) as some sixty small fused loops over a
scan's 16 robots. The kernel library does the same in C++, reading the native kernel's
activations where they lie: the read-out (``motor_from_motor_agent``), the world step with
the next observation (``hcce.world.env.step_noisy``) and the accumulators
(``hcce.brain.measures.update``), in their order, float32. :func:`closed_loop` runs a whole
lifetime, brain steps included, in one FFI call; :func:`env_step` one step after a brain
step (for traces, which record every step). Both do the same arithmetic: the same bits.

Its numbers are its own, not XLA's: sines and cosines come from the kernel library's own
polynomials, and no product is fused into an add that the source does not write as one.
A lifetime therefore follows the XLA loop's trajectory to float32 rounding at first and then
drifts, as any change of the last bits does in a closed loop; its measures, given the same
steps, are the XLA reducer's bit for bit (tested). Which loop a run used is part of what its
numbers depend on (``RolloutConfig.env``).

Packing: the env state and the accumulator of each robot travel as one float32 and one int32
row each (:func:`pack_env`, :func:`pack_acc`), packed once before the scan and unpacked once
after it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from hcce.brain.measures import Acc, ChoiceAcc, PatternAcc
from hcce.neural.native.build import ENV_SUFFIX, LOOP_SUFFIX, Build, load
from hcce.neural.native.step import (
    NativeParams,
    NativeState,
    kernel_attributes,
    kernel_buffers,
)
from hcce.neural.network import readout_weights
from hcce.world.config import WorldConfig
from hcce.world.env import EnvState
from hcce.world.maze import build_maze
from hcce.world.sensors import D_FLOOR, SENSOR_COS, SENSOR_SIN

F32 = np.float32


def world_constants(world: WorldConfig) -> np.ndarray:
    """The ``world`` attribute of the env step: every constant as the float32 the XLA step
    folds in (Python arithmetic in double, then rounded once), in ``env_step.cc``'s order."""
    geo = build_maze(world.maze)
    walls = []
    for (ax, ay), (bx, by) in np.asarray(geo.walls, F32).tolist():
        ex, ey = bx - ax, by - ay
        walls += [ax, ay, ex, ey, 1.0 / (ex * ex + ey * ey)]
    r, s = world.robot, world.sensors
    head = [r.radius, r.wheel_base, r.v_max, r.dt, s.distance_range, s.light_d0 * s.light_d0]
    head += [float(D_FLOOR), geo.cross_y, geo.zone_x, float(geo.junction[1]), world.maze.arm_reach]
    head += [*np.asarray(geo.lamps, F32).ravel(), *np.asarray(geo.reward_sources, F32).ravel()]
    head += [*SENSOR_COS, *SENSOR_SIN, len(geo.walls)]
    return np.asarray(head + walls, F32)


def readout_constants(spec) -> np.ndarray:
    """The ``readout`` attribute: the network's v_max, then per wheel the weights over the
    motor agent's E neurons that ``motor_from_activity`` multiplies by."""
    groups = readout_weights(spec)
    weights = groups[:, 0] - groups[:, 1] if spec.config.readout == "push_pull" else groups[:, 2]
    return np.concatenate([[spec.config.v_max], np.asarray(weights, F32).ravel()]).astype(F32)


def env_sizes(world: WorldConfig, spec, layout, mcfg) -> np.ndarray:
    """The ``sizes`` attribute: protocol sizes, the motor agent's and the measured agents'
    places in the native activations buffer (n = 0 where a measure is off)."""
    names = [a.name for a in spec.agents]

    def place(agent: str | None) -> tuple[int, int]:
        if agent is None:
            return 0, 0
        meta = layout.agent_meta[8 * names.index(agent) : 8 * names.index(agent) + 8]
        return meta[5], meta[0]  # act_off, n_e

    motor = place(spec.motor)
    sizes = [world.pair_steps, world.cue_steps, world.reward_steps, world.trials]
    sizes += [world.hold_steps, world.lifetime_steps, *motor, names.index(spec.motor)]
    sizes += [int(spec.config.readout == "push_pull")]
    for agent in (mcfg.wm_agent, mcfg.c_agent, mcfg.r_agent):
        sizes += place(agent)
    return np.asarray(sizes, np.int64)


def pack_env(env: EnvState) -> tuple[jax.Array, jax.Array]:
    """``EnvState`` with a leading B axis -> ``env_f [B, 5 + 3·2T]``, ``env_i [B, 11 + 2T]``."""
    b = env.heading.shape[0]
    f = jnp.concatenate(
        [
            env.pos,
            env.heading[:, None],
            env.progress[:, None],
            env.reward[:, None],
            env.start_poses.reshape(b, -1),
        ],
        axis=-1,
    ).astype(jnp.float32)
    scalars = (env.t, env.pair, env.k, env.phase, env.choice, env.reward_count, env.bumps)
    scalars += (env.bump, env.cue_side, env.correct_side, env.done)
    i = jnp.concatenate(
        [jnp.stack([x.astype(jnp.int32) for x in scalars], -1), env.cue_sides.astype(jnp.int32)],
        axis=-1,
    )
    return f, i


def unpack_env(f: jax.Array, i: jax.Array, like: EnvState) -> EnvState:
    """:func:`pack_env`'s inverse; ``like`` gives the dtypes."""
    b, pairs = f.shape[0], like.cue_sides.shape[-1]
    names = ("t", "pair", "k", "phase", "choice", "reward_count", "bumps", "bump", "cue_side")
    names += ("correct_side", "done")
    ints = {n: i[:, j].astype(getattr(like, n).dtype) for j, n in enumerate(names)}
    return dataclasses.replace(
        like,
        pos=f[:, 0:2],
        heading=f[:, 2],
        progress=f[:, 3],
        reward=f[:, 4],
        start_poses=f[:, 5:].reshape(b, pairs, 3),
        cue_sides=i[:, 11:].astype(like.cue_sides.dtype),
        **ints,
    )


def _patterns(acc: Acc) -> list[PatternAcc]:
    return [p for p in (acc.wm, acc.c.pattern if acc.c else None, acc.r) if p is not None]


def pack_acc(acc: Acc) -> tuple[jax.Array, jax.Array]:
    """A batched ``Acc`` -> ``acc_f``, ``acc_i`` rows in ``env_step.cc``'s layout."""
    b = acc.bumps.shape[0]
    flat = lambda x: x.reshape(b, -1)  # noqa: E731
    f = [acc.lean_sum[:, None], acc.pair_reward, acc.pair_progress]
    i = [acc.bumps[:, None], acc.lean_steps[:, None], acc.pair_choice, acc.pair_rewarded]
    i += [acc.pair_cue_side, acc.pair_correct_side]
    for name in ("wm", "c", "r"):
        part = getattr(acc, name)
        if part is None:
            continue
        pattern = part.pattern if name == "c" else part
        f.append(flat(pattern.sums))
        i.append(pattern.counts)
        if name == "c":
            f.append(part.buffer)
            i.append(part.buffer_count[:, None])
    return (
        jnp.concatenate([x.astype(jnp.float32) for x in f], axis=-1),
        jnp.concatenate([x.astype(jnp.int32) for x in i], axis=-1),
    )


def unpack_acc(f: jax.Array, i: jax.Array, like: Acc) -> Acc:
    """:func:`pack_acc`'s inverse; ``like`` gives the shapes and dtypes."""
    b, p = f.shape[0], like.pair_reward.shape[-1]
    fo, io = 1 + 2 * p, 2 + 4 * p

    def pattern(old: PatternAcc) -> PatternAcc:
        nonlocal fo, io
        n = old.sums.shape[-1]
        out = PatternAcc(f[:, fo : fo + 2 * n].reshape(b, 2, n), i[:, io : io + 2])
        fo, io = fo + 2 * n, io + 2
        return out

    new = dict(
        lean_sum=f[:, 0],
        pair_reward=f[:, 1 : 1 + p],
        pair_progress=f[:, 1 + p : 1 + 2 * p],
        bumps=i[:, 0],
        lean_steps=i[:, 1],
        pair_choice=i[:, 2 : 2 + p],
        pair_rewarded=i[:, 2 + p : 2 + 2 * p].astype(bool),
        pair_cue_side=i[:, 2 + 2 * p : 2 + 3 * p],
        pair_correct_side=i[:, 2 + 3 * p : 2 + 4 * p],
    )
    if like.wm is not None:
        new["wm"] = pattern(like.wm)
    if like.c is not None:
        c_pattern = pattern(like.c.pattern)
        n = like.c.buffer.shape[-1]
        new["c"] = ChoiceAcc(c_pattern, f[:, fo : fo + n], i[:, io])
        fo, io = fo + n, io + 1
    if like.r is not None:
        new["r"] = pattern(like.r)
    return dataclasses.replace(like, **new)


@dataclasses.dataclass(frozen=True)
class EnvConstants:
    """The env step's attributes for one (world, network layout, measures): static data."""

    world: np.ndarray
    sizes: np.ndarray
    readout: np.ndarray


def env_constants(world: WorldConfig, spec, layout, mcfg) -> EnvConstants:
    return EnvConstants(
        world_constants(world), env_sizes(world, spec, layout, mcfg), readout_constants(spec)
    )


def env_step(
    consts: EnvConstants,
    acts: jax.Array,
    lesion: jax.Array,
    schedule: jax.Array,
    noise: jax.Array,
    packed: tuple[jax.Array, jax.Array, jax.Array, jax.Array],
    build: Build | None = None,
):
    """One step of B robots after the brain's: ``acts [B, n_act]`` the native activations,
    ``lesion [B, n_agents]``, ``schedule [B, 2T]``, ``noise [G, 24]`` the next observation's
    (robots in G equal groups), ``packed`` (env_f, env_i, acc_f, acc_i). Returns the new
    ``packed``, the next observation ``[B, 24]`` and the step's record ``[B, 12]``
    (:func:`trace_fields`)."""
    target = load(build) + ENV_SUFFIX
    env_f, env_i, acc_f, acc_i = packed
    shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in packed]
    shapes.append(jax.ShapeDtypeStruct((acts.shape[0], 24), jnp.float32))
    shapes.append(jax.ShapeDtypeStruct((acts.shape[0], len(TRACE_DTYPES) + 2), jnp.float32))
    call = jax.ffi.ffi_call(target, tuple(shapes), input_output_aliases={4: 0, 5: 1, 6: 2, 7: 3})
    *new, obs, record = call(
        acts,
        lesion.astype(jnp.float32),
        schedule.astype(jnp.int32),
        noise.astype(jnp.float32),
        env_f,
        env_i,
        acc_f,
        acc_i,
        world=consts.world,
        sizes=consts.sizes,
        readout=consts.readout,
    )
    return tuple(new), obs, record


# The trace fields the env step records (hcce.brain.rollout.TRACE_FIELDS), in its columns
# after pos (x, y), with their dtypes in the XLA step's info.
TRACE_DTYPES = {
    "heading": jnp.float32,
    "bump": bool,
    "reward": jnp.float32,
    "phase": jnp.int32,
    "cue_side": jnp.int32,
    "correct_side": jnp.int32,
    "choice": jnp.int32,
    "pair": jnp.int32,
    "k": jnp.int32,
    "progress": jnp.float32,
}


def trace_fields(record: jax.Array) -> dict[str, jax.Array]:
    """The env step's record ``[B, 12]`` as the XLA step's trace fields."""
    out = {"pos": record[:, 0:2]}
    for j, (name, dtype) in enumerate(TRACE_DTYPES.items()):
        out[name] = record[:, 2 + j].astype(dtype)
    return out


def closed_loop(
    consts: EnvConstants,
    nparams: NativeParams,
    nstate: NativeState,
    lesion: jax.Array,
    schedule: jax.Array,
    noise: jax.Array,
    obs: jax.Array,
    packed: tuple[jax.Array, jax.Array, jax.Array, jax.Array],
    threads: int,
    build: Build | None = None,
    gather: bool | None = None,
):
    """``noise.shape[0]`` steps of the whole closed loop in one call: per step the native brain
    step (``hcce.neural.native.native_step``) from the observation, then :func:`env_step`'s
    work; the same numbers as a scan of the two, without the scan. ``noise [steps, G, 24]``,
    ``obs [B, 24]`` the first observation. Returns the brain state and ``packed`` after the
    last step."""
    target = load(build) + LOOP_SUFFIX
    state = (nstate.weights, nstate.acts, *packed)
    shapes = tuple(jax.ShapeDtypeStruct(x.shape, x.dtype) for x in state)
    aliases = {5: 0, 6: 1, 11: 2, 12: 3, 13: 4, 14: 5}
    call = jax.ffi.ffi_call(target, shapes, input_output_aliases=aliases)
    weights, acts, *new = call(
        *kernel_buffers(nparams, nstate),
        lesion.astype(jnp.float32),
        schedule.astype(jnp.int32),
        noise.astype(jnp.float32),
        obs.astype(jnp.float32),
        *packed,
        **kernel_attributes(nparams.layout, True, threads, gather),
        world=consts.world,
        sizes=consts.sizes,
        readout=consts.readout,
    )
    return NativeState(weights=weights, acts=acts), tuple(new)
