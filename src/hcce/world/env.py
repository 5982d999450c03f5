"""The functional T-maze env, gymnax style (docs/model.md §2, §4): ``reset`` and ``step``.

``reset(key, params, config) -> (obs, state)`` and
``step(key, state, action, params, config) -> (obs, state, reward, done, info)`` are pure
functions of one robot; ``config`` is a static, hashable :class:`WorldConfig` (jit with
``static_argnames="config"``), ``params`` and ``state`` are pytrees. :func:`reset_batch` and
:func:`step_batch` ``vmap`` them over B robots, with one key shared by the batch (common
random numbers, §2; the noise is then drawn once per step) or one key per robot.

Timing. State ``t`` is what the robot is at global step ``t``; the observation returned with it
is what the brain reads at step ``t``; ``step`` applies that step's action and returns state
``t + 1``. The ``info`` of a step describes that step: its pair, step within the pair, phase,
cue, correct side, reward and bump, plus the pair's choice and progress as they stand at the
step's end (so a pair's last step reports the pair's outcome; the returned state may already
be the next pair's start). ``reward`` is 1 on the steps whose phase is ``reward``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from hcce.errors import HcceError
from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.maze import build_maze
from hcce.world.robot import clean_action, move
from hcce.world.sensors import (
    distance_readings,
    fusion_fence,
    sensor_frames,
    source_readings,
)

N_OBS = 24  # distance[8], light[8], reward[8]
DEFAULT_CONFIG = WorldConfig()


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvState:
    """Everything about one robot in one lifetime (a pytree; add a leading B axis to batch)."""

    pos: jax.Array  # (2,) centre, m
    heading: jax.Array  # () rad, wrapped to [-π, π)
    t: jax.Array  # () global step in the lifetime
    pair: jax.Array  # () pair index, 0..2T-1 (2T once the lifetime is over)
    k: jax.Array  # () step within the pair, 0..M-1
    phase: jax.Array  # () SAMPLE/DELAY/RESPONSE/REWARD/PARKED
    choice: jax.Array  # () NO_CHOICE/LEFT/RIGHT in this pair
    reward_count: jax.Array  # () reward steps received in this pair
    progress: jax.Array  # () running max of path progress in this pair, [0, 1]
    bumps: jax.Array  # () bumps so far in the lifetime (B of eq. 3)
    bump: jax.Array  # () the move that led to this state was reverted
    cue_side: jax.Array  # () LEFT/RIGHT: this pair's cue
    correct_side: jax.Array  # () LEFT/RIGHT/BOTH: this pair's rewarded arm(s)
    reward: jax.Array  # () reward signal of this state: 1.0 in the reward phase, else 0.0
    cue_sides: jax.Array  # (2T,) cue side of each pair
    start_poses: jax.Array  # (2T, 3) jittered start pose of each pair
    done: jax.Array  # () the lifetime is over


def _geometry(config: WorldConfig):
    return build_maze(config.maze)


def take(table: jax.Array, i: jax.Array) -> jax.Array:
    """``table[i]`` along the leading axis, clamped to the last row, as a chain of selects.

    Under ``vmap`` an index becomes a gather (and a one-hot sum a reduction), both far slower
    on XLA:CPU than these few fused selects over tiny tables (2 sides, 2·T pairs).
    """
    out = table[-1]
    for row in range(table.shape[0] - 2, -1, -1):
        out = jnp.where(i <= row, table[row], out)
    # Fenced: XLA:CPU otherwise re-ran the chain inside every fusion reading the row.
    return fusion_fence(out)


def _pair_values(state: EnvState, params: P.EnvParams):
    cue = take(state.cue_sides, state.pair)
    strategy = take(params.schedule, state.pair)
    return cue, strategy, P.correct_side(cue, strategy)


def observation_noise(key: jax.Array, config: WorldConfig) -> jax.Array:
    """The sensor noise ``[24]`` an observation drawn with ``key`` adds (docs/model.md §4)."""
    # The noise passes a fusion fence (sensors.fusion_fence): without it XLA:CPU fused the
    # draw into every robot.
    return fusion_fence(config.sensors.noise_sigma * jax.random.normal(key, (N_OBS,)))


def observe(key: jax.Array, state: EnvState, config: WorldConfig) -> jax.Array:
    """The 24 noisy readings of ``state``: distance[8], light[8], reward[8]; all 0 if parked."""
    return observe_noisy(observation_noise(key, config), state, config)


def observe_noisy(noise: jax.Array, state: EnvState, config: WorldConfig) -> jax.Array:
    """:func:`observe` with its noise ``[24]`` given (see :func:`observation_noise`)."""
    geo, s = _geometry(config), config.sensors
    r = config.robot.radius
    cue = take(state.cue_sides, state.pair)
    lamp_on = state.k < config.cue_steps
    in_reward = state.phase == P.REWARD
    frames = sensor_frames(state.pos, state.heading, r)  # shared by all 24 sensors
    dist = distance_readings(state.pos, state.heading, geo.walls, r, s.distance_range, frames)
    lamps, sources = jnp.asarray(geo.lamps), jnp.asarray(geo.reward_sources)
    light = source_readings(
        state.pos, state.heading, take(lamps, cue), lamp_on, r, s.light_d0, frames
    )
    side = jnp.maximum(state.choice, 0)  # the chosen arm's source; unused while no choice
    reward = source_readings(
        state.pos, state.heading, take(sources, side), in_reward, r, s.light_d0, frames
    )
    # The readings pass fusion fences (sensors.fusion_fence): without them XLA:CPU fused the
    # ray cast into the concatenate.
    noisy = jnp.clip(jnp.concatenate([dist, light, reward]) + noise, 0.0, 1.0)
    parked = (state.phase == P.PARKED) | state.done
    return jnp.where(parked, 0.0, noisy).astype(jnp.float32)


def reset(
    key: jax.Array, params: P.EnvParams, config: WorldConfig = DEFAULT_CONFIG
) -> tuple[jax.Array, EnvState]:
    """Start a lifetime from its lifetime key: (first observation, state)."""
    geo = _geometry(config)
    poses = P.start_poses(key, config)
    cues = P.cue_sides(key, config)
    i32 = jnp.int32
    state = EnvState(
        pos=poses[0, :2],
        heading=poses[0, 2],
        t=jnp.zeros((), i32),
        pair=jnp.zeros((), i32),
        k=jnp.zeros((), i32),
        phase=jnp.zeros((), i32),
        choice=jnp.full((), P.NO_CHOICE, i32),
        reward_count=jnp.zeros((), i32),
        progress=jnp.zeros((), jnp.float32),
        bumps=jnp.zeros((), i32),
        bump=jnp.zeros((), bool),
        cue_side=cues[0],
        correct_side=P.correct_side(cues[0], params.schedule[0]).astype(i32),
        reward=jnp.zeros((), jnp.float32),
        cue_sides=cues,
        start_poses=poses,
        done=jnp.zeros((), bool),
    )
    state = dataclasses.replace(
        state,
        phase=P.phase_of(
            state.k, state.pos[1], state.choice, state.reward_count, False, config, geo.cross_y
        ),
    )
    return observe(P.reset_noise_key(key), state, config), state


def step(
    key: jax.Array,
    state: EnvState,
    action: jax.Array,
    params: P.EnvParams,
    config: WorldConfig = DEFAULT_CONFIG,
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
    """Apply one step's wheel speeds (m/s; NaN -> 0; clipped to ±v_max); see module doc."""
    return step_noisy(observation_noise(key, config), state, action, params, config)


def step_noisy(
    noise: jax.Array,
    state: EnvState,
    action: jax.Array,
    params: P.EnvParams,
    config: WorldConfig = DEFAULT_CONFIG,
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
    """:func:`step` with the next observation's noise ``[24]`` given (the noise
    :func:`observation_noise` draws from the step key), so a rollout can draw a whole
    lifetime's noise in one batched call instead of once per step."""
    check_action(action)
    geo = _geometry(config)
    cue, strategy, correct = _pair_values(state, params)
    phase = state.phase
    reward = (phase == P.REWARD).astype(jnp.float32)

    # Motion: only while free (sample/delay/response), past hold_steps, lifetime not over.
    free = (phase <= P.RESPONSE) & (state.k >= config.hold_steps) & ~state.done
    pos, heading, bumped = move(
        state.pos,
        state.heading,
        clean_action(action, config.robot),
        geo.walls,
        config.robot,
    )
    # The move passes a fusion fence: without it XLA:CPU recomputed the wall collision test
    # inside each of the ~15 fusions that read the new pose (measured, JAX 0.10).
    pos = fusion_fence(jnp.where(free, pos, state.pos))
    heading = fusion_fence(jnp.where(free, heading, state.heading))
    bump = fusion_fence(bumped & free)

    # Choice: the centre enters an end zone (x beyond ±zone_x in the cross-corridor).
    in_zone = (pos[1] >= geo.cross_y) & (jnp.abs(pos[0]) >= geo.zone_x)
    chose = free & (state.choice == P.NO_CHOICE) & in_zone
    choice = jnp.where(chose, jnp.where(pos[0] > 0, P.RIGHT, P.LEFT), state.choice)
    y_start = take(state.start_poses, state.pair)[1]
    here = P.progress(pos, y_start, float(geo.junction[1]), geo.cross_y, geo.zone_x)
    progress = jnp.where(chose, 1.0, jnp.maximum(state.progress, here))
    reward_count = state.reward_count + (phase == P.REWARD)

    # Advance time; at a pair boundary re-place the robot at the next pair's start.
    t, k = state.t + 1, state.k + 1
    pair_end = (k == config.pair_steps) & ~state.done
    done = state.done | (t >= config.lifetime_steps)
    pair = state.pair + pair_end
    start = take(state.start_poses, pair)
    new = EnvState(
        pos=jnp.where(pair_end & ~done, start[:2], pos),
        heading=jnp.where(pair_end & ~done, start[2], heading),
        t=t,
        pair=pair,
        k=jnp.where(pair_end, 0, k),
        phase=phase,
        choice=jnp.where(pair_end, P.NO_CHOICE, choice),
        reward_count=jnp.where(pair_end, 0, reward_count),
        progress=jnp.where(pair_end, 0.0, progress),
        bumps=state.bumps + bump,
        bump=bump,
        cue_side=state.cue_side,  # set below, once the new pair is known
        correct_side=state.correct_side,
        reward=state.reward,
        cue_sides=state.cue_sides,
        start_poses=state.start_poses,
        done=done,
    )
    new_cue, _, new_correct = _pair_values(new, params)
    new_phase = P.phase_of(
        new.k,
        new.pos[1],
        new.choice,
        new.reward_count,
        P.is_correct(new.choice, new_correct),
        config,
        geo.cross_y,
    )
    new_phase = jnp.where(done, P.PARKED, new_phase).astype(jnp.int32)
    new = dataclasses.replace(
        new,
        phase=new_phase,
        cue_side=new_cue,
        correct_side=new_correct.astype(jnp.int32),
        reward=(new_phase == P.REWARD).astype(jnp.float32),
    )
    # Once the lifetime is over the state is frozen (stepping on is harmless).
    new = jax.tree.map(lambda old, fresh: jnp.where(state.done, old, fresh), state, new)
    obs = observe_noisy(noise, new, config)
    info = {
        "t": state.t,
        "pair": state.pair,
        "k": state.k,
        "phase": phase,
        "cue_side": cue,
        "cue_on": state.k < config.cue_steps,
        "strategy": strategy,
        "correct_side": correct,
        "choice": choice,
        "chose": chose,
        "rewarded": P.is_correct(choice, correct),
        "reward": reward,
        "bump": bump,
        "bumps": new.bumps,
        "progress": progress,
        "pair_end": pair_end,
        "pos": pos,
        "heading": heading,
    }
    return obs, new, reward, done, info


def _key_axis(key: jax.Array) -> int | None:
    """0 if ``key`` holds one key per robot, None if it is one key shared by all."""
    typed = jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
    return 0 if key.ndim > (0 if typed else 1) else None


def reset_batch(
    key: jax.Array, params: P.EnvParams, config: WorldConfig = DEFAULT_CONFIG
) -> tuple[jax.Array, EnvState]:
    """:func:`reset` for B robots: ``params`` with a leading B axis; one key or B keys."""
    return jax.vmap(lambda k, p: reset(k, p, config), in_axes=(_key_axis(key), 0))(key, params)


class ActionError(HcceError, ValueError):
    """An action that is not one robot's two real wheel speeds."""


def check_action(action: object) -> None:
    """One robot's action is two real wheel speeds ``[2]`` (checked at trace time: shapes
    are static, so a jitted step pays nothing)."""
    shape = getattr(action, "shape", None)
    dtype = getattr(action, "dtype", None)
    if shape is None:
        shape, dtype = np.shape(action), np.asarray(action).dtype
    if tuple(shape) != (2,):
        raise ActionError(
            f"action must be two wheel speeds (m/s), shape (2,), got shape {tuple(shape)}"
        )
    if np.dtype(dtype).kind not in "biuf":
        raise ActionError(f"action must be real wheel speeds (m/s), got dtype {dtype}")


def step_batch(
    key: jax.Array,
    state: EnvState,
    action: jax.Array,
    params: P.EnvParams,
    config: WorldConfig = DEFAULT_CONFIG,
):
    """:func:`step` for B robots: state, action (B, 2), params batched; one key or B keys."""
    draw = lambda k: observation_noise(k, config)  # noqa: E731
    noise = draw(key) if _key_axis(key) is None else jax.vmap(draw)(key)
    return step_batch_noisy(noise, state, action, params, config)


def step_batch_noisy(
    noise: jax.Array,
    state: EnvState,
    action: jax.Array,
    params: P.EnvParams,
    config: WorldConfig = DEFAULT_CONFIG,
):
    """:func:`step_noisy` for B robots: one noise ``[24]`` shared by all, or ``[B, 24]``."""
    fn = lambda n, s, a, p: step_noisy(n, s, a, p, config)  # noqa: E731
    axis = 0 if noise.ndim == 2 else None
    return jax.vmap(fn, in_axes=(axis, 0, 0, 0))(noise, state, action, params)
