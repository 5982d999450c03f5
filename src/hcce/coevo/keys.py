"""The engine's key-derivation tree (docs/model.md §2, §10). Changing it breaks shipped runs.

::

    run    = jax.random.key(seed)                       (threefry2x32)
    ├─ fold_in(run, 0) = epochs
    │    └─ fold_in(epochs, e) = epoch e
    │         ├─ fold_in(epoch, 0) = operators   ─┐ per species: numpy PCG64 seeded by
    │         ├─ fold_in(epoch, 1) = coverage    ─┘ SeedSequence([*key_data, crc32(name)])
    │         │     (coverage base of the first epoch: branch id COVERAGE_BASE)
    │         └─ fold_in(epoch, 2) = evaluation  (handed to evaluate())
    │              └─ fold_in(·, task) -> fold_in(·, l): lifetime l of task (file order),
    │                 :func:`lifetime_keys`; pair and step keys below it are the world's
    ├─ fold_in(run, 1) = init  → per species as above (initial populations)
    ├─ fold_in(run, 2) = champion → fold_in(champion, l): lifetime l of the champion
    │                               re-evaluation (no epoch ever uses these keys)
    └─ fold_in(run, 3) = replay → fold_in(replay, l): lifetime l of a replay (the seed is
                                  the replay's own, not the run's), :func:`replay_lifetime_keys`

So every random choice is a function of (seed, epoch, stream, species) only: never of batch
size, chunking or evaluation order. The species branch is the CRC-32 of the species' name,
so declaring species in another order changes nothing.
"""

from __future__ import annotations

import jax
import numpy as np

from .errors import CoevoError

DOMAIN_EPOCHS, DOMAIN_INIT, DOMAIN_CHAMPION, DOMAIN_REPLAY = 0, 1, 2, 3
STREAM_OPERATORS, STREAM_COVERAGE, STREAM_EVALUATION = 0, 1, 2
# Branch of the coverage stream for the first epoch's random base assembly (the hierarchy
# rejects a species name whose crc32 equals it).
COVERAGE_BASE = 0xFFFFFFFF


def check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise CoevoError(f"run seed must be an int in [0, 2**63), got {seed!r}")
    return int(seed)


def run_key(seed: int) -> jax.Array:
    return jax.random.key(check_seed(seed))


def domain_key(seed: int, domain: int) -> jax.Array:
    return jax.random.fold_in(run_key(seed), domain)


def epoch_key(seed: int, epoch: int) -> jax.Array:
    return jax.random.fold_in(domain_key(seed, DOMAIN_EPOCHS), epoch)


def stream_key(seed: int, epoch: int, stream: int) -> jax.Array:
    return jax.random.fold_in(epoch_key(seed, epoch), stream)


def evaluation_key(seed: int, epoch: int) -> jax.Array:
    """The evaluation key of an epoch: common to all its assemblies (common random numbers)."""
    return stream_key(seed, epoch, STREAM_EVALUATION)


def champion_key(seed: int, lifetime: int) -> jax.Array:
    """The key of champion re-evaluation lifetime ``lifetime``."""
    return jax.random.fold_in(domain_key(seed, DOMAIN_CHAMPION), lifetime)


def replay_key(seed: int) -> jax.Array:
    """The base of a replay's lifetimes, and of an evaluation run on replay seeds."""
    return domain_key(seed, DOMAIN_REPLAY)


def replay_lifetime_keys(seed: int, lifetimes: int) -> jax.Array:
    """``[lifetimes]`` keys of a replay on ``seed``."""
    base = replay_key(seed)
    return jax.numpy.stack([jax.random.fold_in(base, i) for i in range(lifetimes)])


def lifetime_keys(evaluation_key: jax.Array, n_tasks: int, n_lifetimes: int) -> jax.Array:
    """``[n_tasks, n_lifetimes]`` lifetime keys under an evaluation key (the tree above)."""
    return jax.numpy.stack(
        [
            jax.numpy.stack(
                [
                    jax.random.fold_in(jax.random.fold_in(evaluation_key, t), l)
                    for l in range(n_lifetimes)
                ]
            )
            for t in range(n_tasks)
        ]
    )


def key_words(key: jax.Array) -> tuple[int, ...]:
    return tuple(int(w) for w in np.asarray(jax.random.key_data(key)).reshape(-1))


def branch_rng(words: tuple[int, ...], branch: int) -> np.random.Generator:
    """The numpy generator of one species (``branch``) below a stream key's ``words``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([*words, int(branch)])))


def init_words(seed: int) -> tuple[int, ...]:
    return key_words(domain_key(seed, DOMAIN_INIT))


def stream_words(seed: int, epoch: int, stream: int) -> tuple[int, ...]:
    return key_words(stream_key(seed, epoch, stream))
