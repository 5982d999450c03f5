"""Scripted controllers and an open-loop rollout, for tests, demos and benchmarks.

Not part of the model (the brain drives the robot there): a pose-feedback driver that goes up
the stem's axis and turns into a chosen arm, an oracle that picks the arm a strategy rewards
(or the wrong one), a Braitenberg wall-avoider, and :func:`rollout`, a ``lax.scan`` of the
functional env over one lifetime under any ``policy(obs, state) -> action``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.env import DEFAULT_CONFIG, EnvState, reset, step, take
from hcce.world.maze import build_maze
from hcce.world.robot import wrap_angle

Policy = Callable[[jax.Array, EnvState], jax.Array]


def drive_to_arm(
    state: EnvState, side: jax.Array, config: WorldConfig = DEFAULT_CONFIG, speed: float = 0.9
) -> jax.Array:
    """Wheel speeds steering the robot up the stem, then into arm ``side`` (LEFT/RIGHT).

    Aims at the junction centre until the centre is 1 cm below it, then at the end-zone centre
    of the chosen arm; turns on the spot while the heading error exceeds 90°.
    """
    geo = build_maze(config.maze)
    robot = config.robot
    jy = float(geo.junction[1])
    arm_x = float(geo.reward_sources[1, 0]) * jnp.where(side == P.RIGHT, 1.0, -1.0)
    in_stem = state.pos[1] < jy - 0.01
    target = jnp.where(in_stem, jnp.array([0.0, jy]), jnp.stack([arm_x, jnp.asarray(jy)]))
    delta = target - state.pos
    err = wrap_angle(jnp.arctan2(delta[1], delta[0]) - state.heading)
    v = speed * robot.v_max * jnp.maximum(jnp.cos(err), 0.0)
    omega = 0.5 * err / robot.dt  # correct half the error per step
    half = 0.5 * omega * robot.wheel_base
    return jnp.clip(jnp.stack([v - half, v + half]), -robot.v_max, robot.v_max)


def oracle_side(state: EnvState, params: P.EnvParams, correct: bool = True) -> jax.Array:
    """The arm the current pair's strategy rewards (the cue side under `any`), or the other."""
    cue = take(state.cue_sides, state.pair)
    side = P.correct_side(cue, take(params.schedule, state.pair))
    side = jnp.where(side == P.BOTH, cue, side)
    return side if correct else 1 - side


def oracle_policy(
    params: P.EnvParams, correct: bool = True, config: WorldConfig = DEFAULT_CONFIG
) -> Policy:
    """A policy that drives to the correct (or the wrong) arm of every pair."""
    return lambda obs, state: drive_to_arm(state, oracle_side(state, params, correct), config)


def braitenberg_policy(config: WorldConfig = DEFAULT_CONFIG) -> Policy:
    """Drive forward, turning away from the side whose distance sensors read more."""
    v_max = config.robot.v_max

    def policy(obs: jax.Array, state: EnvState) -> jax.Array:
        left = obs[..., 1] + obs[..., 2]
        right = obs[..., 6] + obs[..., 7]
        front = obs[..., 0]
        base = v_max * (1.0 - front)
        return jnp.stack([base + v_max * (left - right), base - v_max * (left - right)], -1)

    return policy


def rollout(
    lifetime_key: jax.Array,
    params: P.EnvParams,
    policy: Policy,
    config: WorldConfig = DEFAULT_CONFIG,
    steps: int | None = None,
) -> tuple[EnvState, dict[str, jax.Array]]:
    """Run one robot for ``steps`` (default a whole lifetime): (final state, trace).

    The trace stacks each step's ``info`` plus ``"obs"``, the observation the policy read at
    that step, and ``"action"``, the action it chose. Step ``t`` uses
    :func:`~hcce.world.protocol.step_key` ``(lifetime_key, t)``, the same keys the Gymnasium
    env uses. Jit it inside a function that builds the policy (so traced params stay traced);
    ``vmap`` it over robots.
    """
    steps = config.lifetime_steps if steps is None else steps
    obs, state = reset(lifetime_key, params, config)

    def body(carry, t):
        obs, state = carry
        action = policy(obs, state)
        new_obs, state, _, _, info = step(
            P.step_key(lifetime_key, t), state, action, params, config
        )
        return (new_obs, state), {**info, "obs": obs, "action": action}

    (_, state), infos = jax.lax.scan(body, (obs, state), jnp.arange(steps))
    return state, infos
