"""The closed loop: B assemblies' brains driving B robots through whole lifetimes, one jitted
``lax.scan`` of 2·T·M steps (DESIGN §3–§5, §10).

Per step t: the brain reads the observation of step t and takes one network step; the motor
agent's new excitatory activations give the wheel speeds; the world applies them and returns
step t's events (``info``) and the observation of step t+1. Measures are reduced on the fly
(``Reducer``: init / update / finalize, one assembly, ``vmap``-ed), so memory does not grow
with steps; ``trace=True`` also returns the whole per-step record, for replay and figures.
The activations the reducer sees with step t's events are the ones the brain computed from
step t's observation (a(t+1)).

Strategy schedules, keys and lesion masks are traced inputs with a leading B axis, so tasks,
reversals and lesions batch together without recompiling.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from hcce.brain.backend import brain_ops, read_out
from hcce.neural.params import NetworkParams
from hcce.world.config import WorldConfig
from hcce.world.env import reset_batch, step_batch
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
    Returns ``(reduced, record)``: the reducer's output per assembly (or None) and, with
    ``trace``, the per-step fields ``[steps, B, ...]`` and activations (else None).
    """
    ops = brain_ops(config.backend)
    world = config.world
    env_params = EnvParams(schedule=schedule)
    prepared = ops.prepare(params)
    batch, groups = schedule.shape[0], keys.shape[0]
    if batch % groups:
        raise ValueError(f"{groups} lifetime keys cannot split a batch of {batch} assemblies")
    split = lambda tree: jax.tree.map(lambda x: x.reshape(groups, -1, *x.shape[1:]), tree)  # noqa: E731
    merge = lambda tree: jax.tree.map(lambda x: x.reshape(batch, *x.shape[2:]), tree)  # noqa: E731
    grouped = split(env_params)
    obs, env = merge(jax.vmap(lambda k, p: reset_batch(k, p, world))(keys, grouped))
    brain = ops.init(prepared, params)
    acc = jax.vmap(lambda _: reducer.init())(schedule) if reducer else None

    def world_step(env, action, t):
        def one_group(key, env, action, p):
            return step_batch(step_key(key, t), env, action, p, world)

        out = jax.vmap(one_group)(keys, split(env), split(action), grouped)
        return merge(out)

    def body(carry, t):
        env, brain, acc, obs = carry
        brain = ops.step(prepared, brain, obs, lesion)
        action, acts = read_out(ops, prepared, brain, lesion, config.record)
        obs, env, _, _, info = world_step(env, action, t)
        if reducer:
            acc = jax.vmap(reducer.update)(acc, info, acts)
        out = ({f: info[f] for f in TRACE_FIELDS}, acts) if trace else None
        return (env, brain, acc, obs), out

    steps = jnp.arange(world.lifetime_steps)
    (env, brain, acc, obs), record = jax.lax.scan(body, (env, brain, acc, obs), steps)
    reduced = jax.vmap(reducer.finalize)(acc) if reducer else None
    return reduced, record


@partial(jax.jit, static_argnames=("config", "reducer", "trace"))
def lifetimes_jit(params, keys, schedule, lesion, config, reducer=None, trace=False):
    """:func:`lifetimes`, compiled once per (shapes, config, reducer, trace)."""
    return lifetimes(params, keys, schedule, lesion, config, reducer, trace)
