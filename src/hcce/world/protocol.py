"""The delayed-response protocol (docs/model.md §4, §5): phases, strategies, cue orders, progress.

A lifetime is ``T`` trials of two sample-response pairs (``2·T`` pairs of ``M`` steps). Each
trial has one pair per cue side, in an order drawn from the lifetime key. The strategy is a
traced per-pair schedule (``EnvParams.schedule``), so one compiled step serves SS, OS, `any`
and reversals mid-lifetime.

Key tree below the lifetime key (fixed: shipped champions depend on it)::

    lifetime_key
    ├── fold_in(·, 0) -> fold_in(·, trial)  bernoulli: is the trial's first cue on the right
    ├── fold_in(·, 1) -> fold_in(·, pair)   uniform(3) in [-1, 1]: start jitter (x, y, heading)
    ├── fold_in(·, 2) -> fold_in(·, t)      step_key(lifetime_key, t): noise of obs after step t
    └── fold_in(·, 3)                        noise of the first observation (reset)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hcce.world.config import WorldConfig, WorldConfigError
from hcce.world.maze import LEFT, RIGHT

# Phases of a pair (docs/model.md §4).
SAMPLE, DELAY, RESPONSE, REWARD, PARKED = 0, 1, 2, 3, 4
PHASE_NAMES = ("sample", "delay", "response", "reward", "parked")
# Strategies (per pair, traced).
SS, OS, ANY = 0, 1, 2
STRATEGIES = {"ss": SS, "os": OS, "any": ANY}
# Sides: LEFT = 0, RIGHT = 1 (hcce.world.maze); the correct side may be BOTH (strategy `any`).
BOTH = 2
# The robot's choice in a pair: none yet, or the side of the end zone it entered.
NO_CHOICE = -1

_STREAM_CUES, _STREAM_PAIRS, _STREAM_STEPS, _STREAM_RESET = 0, 1, 2, 3

__all__ = ["BOTH", "LEFT", "NO_CHOICE", "RIGHT"]  # re-exported for convenience


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvParams:
    """Traced env parameters: the strategy (SS/OS/ANY) of each of the 2·T pairs."""

    schedule: jax.Array  # int32 (2·T,), or (B, 2·T) for a batch


def strategy_id(name: str | int) -> int:
    """``"ss"``/``"os"``/``"any"`` (or its id) -> its id; a clear error otherwise."""
    if isinstance(name, str):
        if name.lower() not in STRATEGIES:
            raise WorldConfigError(
                f"unknown strategy {name!r}; choose one of: {', '.join(STRATEGIES)}"
            )
        return STRATEGIES[name.lower()]
    if isinstance(name, bool) or int(name) != name or int(name) not in STRATEGIES.values():
        raise WorldConfigError(f"unknown strategy id {name!r}; ids are 0 (ss), 1 (os), 2 (any)")
    return int(name)


def strategy_schedule(strategy: str | int | Sequence[str | int], config: WorldConfig) -> np.ndarray:
    """A per-pair schedule (int32, length 2·T) from one strategy or one per pair.

    ``strategy_schedule("os", cfg)``; a reversal: ``["ss"] * 6 + ["os"] * 6`` for T = 6.
    """
    if isinstance(strategy, str | int | np.integer):
        return np.full(config.n_pairs, strategy_id(strategy), np.int32)
    ids = [strategy_id(s) for s in strategy]
    if len(ids) != config.n_pairs:
        raise WorldConfigError(
            f"a strategy schedule needs one entry per pair (2·T = {config.n_pairs}), got {len(ids)}"
        )
    return np.asarray(ids, np.int32)


def make_params(
    config: WorldConfig, strategy: str | int | Sequence[str | int] = "ss", batch: int | None = None
) -> EnvParams:
    """Env params for one robot, or ``batch`` robots sharing the schedule (leading B axis)."""
    schedule = jnp.asarray(strategy_schedule(strategy, config))
    if batch is not None:
        schedule = jnp.broadcast_to(schedule, (batch, config.n_pairs))
    return EnvParams(schedule=schedule)


def correct_side(cue_side: jax.Array, strategy: jax.Array) -> jax.Array:
    """The rewarded arm: the cue's side (SS), the other (OS), or BOTH (any)."""
    return jnp.where(strategy == SS, cue_side, jnp.where(strategy == OS, 1 - cue_side, BOTH))


def is_correct(choice: jax.Array, correct: jax.Array) -> jax.Array:
    """Whether an end-zone choice (LEFT/RIGHT) is rewarded; NO_CHOICE never is."""
    return (choice != NO_CHOICE) & ((correct == BOTH) | (choice == correct))


def step_key(lifetime_key: jax.Array, t: int | jax.Array) -> jax.Array:
    """The key of global step ``t`` (0 ≤ t < 2·T·M) of the lifetime: pass it to ``step``."""
    return jax.random.fold_in(jax.random.fold_in(lifetime_key, _STREAM_STEPS), t)


def reset_noise_key(lifetime_key: jax.Array) -> jax.Array:
    """The key of the first observation's noise."""
    return jax.random.fold_in(lifetime_key, _STREAM_RESET)


def cue_sides(lifetime_key: jax.Array, config: WorldConfig) -> jax.Array:
    """Cue side (LEFT/RIGHT) of every pair (2·T,): each trial has one of each, order drawn."""
    trials = jnp.arange(config.trials)
    first = jax.vmap(lambda i: _trial_first_cue(lifetime_key, i))(trials)
    return jnp.stack([first, 1 - first], -1).reshape(-1)


def first_cue(lifetime_key: jax.Array) -> jax.Array:
    """Cue side of a lifetime's first pair: ``cue_sides(key, config)[0]`` for every T."""
    return _trial_first_cue(lifetime_key, 0)


def _trial_first_cue(lifetime_key: jax.Array, trial) -> jax.Array:
    base = jax.random.fold_in(lifetime_key, _STREAM_CUES)
    first_right = jax.random.bernoulli(jax.random.fold_in(base, trial))
    return jnp.where(first_right, RIGHT, LEFT).astype(jnp.int32)


COUNTERBALANCE_TRIES = 64  # candidates per lifetime: all 64 miss with probability 2**-64


@jax.jit
def counterbalanced_keys(keys: jax.Array) -> jax.Array:
    """``[tasks, L]`` lifetime keys with lifetime 2k+1 of each task re-keyed where needed so
    that its first cue is the other side than lifetime 2k's: it keeps its key if that is so
    already, else takes the first ``fold_in(key, j)``, j = 1, 2, ..., whose first cue differs.
    Lifetime 2k (and an odd L's last one) keeps its key, so the pairs are as independent as
    before in everything but that first cue. Integer arithmetic only (threefry): the same keys
    on every machine."""
    pairs = keys.shape[1] // 2
    if pairs == 0:
        return keys
    cues = jax.vmap(jax.vmap(first_cue))
    even, odd = keys[:, 0 : 2 * pairs : 2], keys[:, 1 : 2 * pairs : 2]
    rekey = jax.vmap(lambda j: jax.vmap(jax.vmap(lambda k: jax.random.fold_in(k, j)))(odd))
    tries = rekey(jnp.arange(1, COUNTERBALANCE_TRIES))
    candidates = jnp.concatenate([odd[None], tries])  # [tries, tasks, pairs], the key first
    hit = jax.vmap(cues)(candidates) != cues(even)[None]
    first = jnp.argmax(hit, axis=0)  # the first that differs (0, kept as drawn, if none)
    data = jax.random.key_data(candidates)
    chosen = jnp.take_along_axis(data, first[None, ..., None], axis=0)[0]
    data = jax.random.key_data(keys).at[:, 1 : 2 * pairs : 2].set(chosen)
    return jax.random.wrap_key_data(data, impl=jax.random.key_impl(keys))


def start_poses(lifetime_key: jax.Array, config: WorldConfig) -> jax.Array:
    """Jittered start pose (x, y, heading) of every pair (2·T, 3)."""
    maze = config.maze
    base = jax.random.fold_in(lifetime_key, _STREAM_PAIRS)

    def one(p: jax.Array) -> jax.Array:
        u = jax.random.uniform(jax.random.fold_in(base, p), (3,), minval=-1.0, maxval=1.0)
        scale = jnp.array([maze.jitter_xy, maze.jitter_xy, np.deg2rad(maze.jitter_heading_deg)])
        nominal = jnp.array([maze.start_x, maze.start_y, maze.start_heading])
        return (nominal + scale * u).astype(jnp.float32)

    return jax.vmap(one)(jnp.arange(config.n_pairs))


def progress(pos: jax.Array, y_start: jax.Array, junction_y: float, cross_y: float, zone_x: float):
    """Path progress in [0, 1] of a centre at ``pos`` (docs/model.md §5, ours).

    The path runs from this pair's start height up the stem's axis to the junction centre, then
    along either arm's axis to its end zone; progress is the stem part plus, once in the
    cross-corridor, the distance towards the nearer arm, over the path length. It is 0 at the
    start; the caller sets it to 1 on entering an end zone and keeps its running maximum.
    """
    stem = junction_y - y_start
    along_stem = jnp.clip(pos[1] - y_start, 0.0, stem)
    along_arm = jnp.where(pos[1] >= cross_y, jnp.minimum(jnp.abs(pos[0]), zone_x), 0.0)
    return jnp.clip((along_stem + along_arm) / (stem + zone_x), 0.0, 1.0)


def phase_of(
    k: jax.Array,
    y: jax.Array,
    choice: jax.Array,
    reward_count: jax.Array,
    rewarded: jax.Array,
    config: WorldConfig,
    cross_y: float,
) -> jax.Array:
    """The phase of a state: reward/parked once chosen, else sample, delay (stem), response."""
    chosen_phase = jnp.where(rewarded & (reward_count < config.reward_steps), REWARD, PARKED)
    free_phase = jnp.where(k < config.cue_steps, SAMPLE, jnp.where(y < cross_y, DELAY, RESPONSE))
    return jnp.where(choice != NO_CHOICE, chosen_phase, free_phase).astype(jnp.int32)
