"""Benchmark of the robot world (docs/model.md §2, §9): world robot-steps/s, batched vs. one by one.

Measures, in one run and side by side:

- the batched functional env (``step_batch`` inside ``lax.scan``, one jitted chunk) at B = 1
  and B = 1024 robots, driven by a Braitenberg wall-avoider so the robots move and bump, with
  one key shared by the batch (common random numbers, as the closed loop runs it) and, at the
  largest B, with one key per robot;
- a per-robot Python loop: one robot stepped at a time through the jitted single-robot step;
- the plain NumPy float64 reference (:mod:`hcce.world.reference`), one robot at a time;
- side by side, the closed loop (``hcce.brain.rollout``, the fastest brain path available:
  native on CPU where it loads, else JAX; random stage-2 genomes) against the world alone at
  the same B, steps and keys (one per robot, as the closed loop passes them): the world's share
  of a closed-loop step (target: at most 10 %).

It prints robot-steps/s and each rate's ratio to the jitted per-robot loop. ``quick=True`` uses
tiny sizes (a smoke test). Compile time is excluded (each function is run once first).
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console
from rich.table import Table

from hcce.bench.timing import best_time
from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.env import reset, reset_batch, step, step_batch
from hcce.world.reference import ReferenceEnv
from hcce.world.scripted import braitenberg_policy


@partial(jax.jit, static_argnames=("config", "steps", "per_robot_keys"))
def _batched_chunk(key, params, config: WorldConfig, steps: int, per_robot_keys: bool):
    batch = params.schedule.shape[0]
    keys = jax.random.split(key, batch) if per_robot_keys else key
    obs, state = reset_batch(keys, params, config)
    policy = braitenberg_policy(config)

    def body(carry, t):
        obs, state = carry
        if per_robot_keys:
            k = jax.vmap(P.step_key, in_axes=(0, None))(keys, t)
        else:
            k = P.step_key(key, t)
        obs, state, reward, _, _ = step_batch(k, state, policy(obs, state), params, config)
        return (obs, state), reward

    (obs, state), rewards = jax.lax.scan(body, (obs, state), jnp.arange(steps))
    return obs, state.bumps, rewards.sum()


@partial(jax.jit, static_argnames="config")
def _single_step(key, t, obs, state, params, config: WorldConfig):
    action = braitenberg_policy(config)(obs, state)
    return step(P.step_key(key, t), state, action, params, config)[:2]


def measure(
    batch_sizes: tuple[int, ...], steps: int, loop_steps: int, repeats: int = 3
) -> dict[str, float]:
    """Robot-steps/s; keys ``B=<n>``, ``B=<n> own keys``, ``loop``, ``numpy reference``."""
    config = WorldConfig()
    key = jax.random.key(0)
    rates: dict[str, float] = {}
    for b in batch_sizes:
        params = P.make_params(config, "ss", batch=b)
        seconds = best_time(
            lambda p=params: _batched_chunk(key, p, config, steps, False), repeats, warmup=True
        )
        rates[f"B={b}"] = b * steps / seconds
    b = max(batch_sizes)
    params = P.make_params(config, "ss", batch=b)
    seconds = best_time(
        lambda: _batched_chunk(key, params, config, steps, True), repeats, warmup=True
    )
    rates[f"B={b} own keys"] = b * steps / seconds

    one = P.make_params(config, "ss")
    obs0, state0 = jax.jit(reset, static_argnames="config")(key, one, config)

    def loop():
        obs, state = obs0, state0
        for t in range(loop_steps):
            obs, state = _single_step(key, t, obs, state, one, config)
        return obs

    rates["loop"] = loop_steps / best_time(loop, 1, warmup=True)

    ref = ReferenceEnv(
        config,
        np.asarray(state0.cue_sides),
        np.asarray(state0.start_poses, np.float64),
        np.asarray(one.schedule),
    )
    noise, action = np.zeros(24), np.array([0.1, 0.12])
    start = time.perf_counter()
    for _ in range(loop_steps):
        ref.observe(noise)
        ref.step(action)
    rates["numpy reference"] = loop_steps / (time.perf_counter() - start)
    return rates


def closed_loop_share(batch: int, config: WorldConfig, repeats: int = 3) -> dict[str, Any]:
    """Closed-loop assembly-steps/s vs. world-alone robot-steps/s, same B, steps and keys."""
    from hcce.bench.models import stage2_spec
    from hcce.bench.network import random_genomes
    from hcce.brain.backend import resolve_backend
    from hcce.brain.rollout import Reducer, RolloutConfig, lifetimes_jit
    from hcce.neural.params import build_params

    spec = stage2_spec()
    backend = resolve_backend("auto")
    net = build_params(spec, random_genomes(spec, batch))
    keys = jax.random.split(jax.random.key(0), batch)
    schedule = P.make_params(config, "ss", batch=batch).schedule
    lesion = jnp.zeros((batch, len(spec.agents)))
    # A reducer that reads the world's output, so nothing is dead code.
    reducer = Reducer(
        init=lambda: jnp.float32(0.0),
        update=lambda acc, info, acts: acc + info["reward"] + info["progress"],
        finalize=lambda acc: {"sum": acc},
    )
    rollout = RolloutConfig(world=config, backend=backend)
    loop_s = best_time(
        lambda: lifetimes_jit(net, keys, schedule, lesion, rollout, reducer), repeats, warmup=True
    )
    params = P.make_params(config, "ss", batch=batch)
    steps = config.lifetime_steps
    world_s = best_time(
        lambda: _batched_chunk(jax.random.key(0), params, config, steps, True), repeats, warmup=True
    )
    n = batch * steps
    return {
        "backend": backend,
        "closed": n / loop_s,
        "world": n / world_s,
        "share": world_s / loop_s,
    }


def run(quick: bool = False, console: Console | None = None) -> dict[str, float]:
    """Print world robot-steps/s for B = 1 and B = 1024 and the ratio to a per-robot loop."""
    console = console or Console()
    if quick:
        rates = measure(batch_sizes=(1, 8), steps=20, loop_steps=10, repeats=1)
    else:
        rates = measure(batch_sizes=(1, 1024), steps=2400, loop_steps=400)
    table = Table(title=f"hcce.world step, {jax.devices()[0].platform}, {len(jax.devices())} dev")
    table.add_column("configuration")
    table.add_column("robot-steps/s", justify="right")
    table.add_column("× loop", justify="right")
    for name, rate in rates.items():
        table.add_row(name, f"{rate:,.0f}", f"{rate / rates['loop']:,.1f}")
    console.print(table)
    console.print(
        "batched: step_batch in lax.scan, one key shared by the batch unless 'own keys'; "
        "loop: one robot at a time through the jitted single-robot step; numpy reference: "
        "hcce.world.reference, one robot at a time"
    )
    batch = 8 if quick else 1024
    world = WorldConfig(trials=1, pair_steps=20) if quick else WorldConfig(trials=1)
    side = closed_loop_share(batch, world, repeats=1 if quick else 3)
    console.print(
        f"side by side, B={batch}, {world.lifetime_steps} steps, a key per robot: closed loop "
        f"({side['backend']} brain) {side['closed']:,.0f} assembly-steps/s, world alone "
        f"{side['world']:,.0f} robot-steps/s: the world is {side['share']:.1%} of a "
        "closed-loop step (target <= 10%)"
    )
    rates["closed loop"] = side["closed"]
    rates["world share"] = side["share"]
    return rates
