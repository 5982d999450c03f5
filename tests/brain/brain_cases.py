"""Shared small closed-loop cases for the brain tests (one compiled shape, reused)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec
from hcce.world.config import WorldConfig
from hcce.world.protocol import strategy_schedule

WORLD = WorldConfig(pair_steps=40, cue_steps=5, trials=1)
SPEC = NetworkSpec(
    agents=(AgentSpec("A", (3, 3), (2, 1)), AgentSpec("SC", (2, 2), (1, 1))),
    links=(LinkSpec("distance", "A"), LinkSpec("light", "A"), LinkSpec("A", "SC")),
    motor="SC",
)
B = 6


def genomes(seed: int, b: int = B) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {name: rng.random((b, n)) for name, n in SPEC.genome_lengths().items()}
    out["SC"][:, 30] = 1.0  # alpha = 1: the motor agent follows its drive at once
    out["SC"][:, 2] = 0.0  # no I->E in SC, so it drives
    return out


def inputs(strategy: str = "ss", b: int = B, seed: int = 0):
    keys = jnp.stack([jax.random.key(seed)] * b)
    schedule = jnp.broadcast_to(jnp.asarray(strategy_schedule(strategy, WORLD)), (b, 2))
    lesion = jnp.zeros((b, len(SPEC.agents)), jnp.float32)
    return keys, schedule, lesion
