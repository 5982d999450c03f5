"""The JAX env against the plain NumPy float64 reference (hcce.world.reference), step by step."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hcce.world import (
    REWARD,
    WorldConfig,
    braitenberg_policy,
    make_params,
    oracle_policy,
    reset,
    rollout,
    step_key,
)
from hcce.world.protocol import reset_noise_key
from hcce.world.reference import ReferenceEnv

CFG = WorldConfig(trials=1, pair_steps=100)
KEY = jax.random.key(21)


@functools.partial(jax.jit, static_argnames="kind")
def drive(key, params, kind: str):
    policy = oracle_policy(params, True, CFG) if kind == "oracle" else braitenberg_policy(CFG)
    return rollout(key, params, policy, CFG)[1]["action"]


@jax.jit
def replay(key, params, actions):
    return rollout(key, params, lambda obs, state: actions[state.t], CFG)[1]


def noise_of(key) -> np.ndarray:
    """The noise of observation t (t = 0 from reset, t + 1 from step t's key), float64."""
    sigma = CFG.sensors.noise_sigma
    first = jax.random.normal(reset_noise_key(key), (24,))
    rest = jax.vmap(lambda t: jax.random.normal(step_key(key, t), (24,)))(
        jnp.arange(CFG.lifetime_steps)
    )
    return sigma * np.vstack([np.asarray(first), np.asarray(rest)]).astype(np.float64)


@pytest.mark.parametrize(
    ("kind", "strategy"), [("oracle", "os"), ("oracle", "any"), ("walk", "ss")]
)
def test_the_jax_env_matches_the_numpy_reference(kind: str, strategy: str) -> None:
    params = make_params(CFG, strategy)
    if kind == "walk":  # wall-following with bumps, plus a NaN and out-of-range speeds
        actions = np.asarray(drive(KEY, params, "walk")).copy()
        actions[3] = [np.nan, 0.1]
        actions[50:60] = [0.3, 0.25]
    else:
        actions = np.asarray(drive(KEY, params, "oracle"))
    trace = jax.tree.map(np.asarray, replay(KEY, params, jnp.asarray(actions, jnp.float32)))
    _, state = reset(KEY, params, CFG)
    ref = ReferenceEnv(
        CFG,
        np.asarray(state.cue_sides),
        np.asarray(state.start_poses, np.float64),
        np.asarray(params.schedule),
    )
    noise = noise_of(KEY)
    for t in range(CFG.lifetime_steps):
        np.testing.assert_allclose(trace["obs"][t], ref.observe(noise[t]), atol=2e-4, err_msg=t)
        out = ref.step(actions[t].astype(np.float64))
        for name in ("phase", "choice", "chose", "bump", "reward"):
            assert trace[name][t] == out[name], (t, name)
        np.testing.assert_allclose(trace["pos"][t], out["pos"], atol=2e-5, err_msg=t)
        assert trace["progress"][t] == pytest.approx(out["progress"], abs=1e-4)
    if kind == "oracle":
        assert (trace["phase"] == REWARD).sum() == 20
    else:
        assert trace["bump"].sum() > 0
