"""The batched API gives what stepping each robot alone gives (docs/model.md §2, §4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from hcce.world import (
    EnvParams,
    WorldConfig,
    make_params,
    reset,
    reset_batch,
    step,
    step_batch,
    step_key,
)

CFG = WorldConfig(trials=1, pair_steps=40)  # short pairs: pair ends and re-placement included
B, STEPS = 4, 90


def random_actions(seed: int) -> jax.Array:
    """Mostly forward, some turning, a NaN, beyond-range speeds: (STEPS, B, 2)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.05, 0.2, (STEPS, B, 2)).astype(np.float32)
    a[5, 1, 0] = np.nan
    return jnp.asarray(a)


def run_batched(keys, params, actions, shared: bool):
    def body(carry, inp):
        obs, state = carry
        t, action = inp
        k = step_key(keys, t) if shared else jax.vmap(step_key, (0, None))(keys, t)
        obs, state, reward, done, info = step_batch(k, state, action, params, CFG)
        return (obs, state), (obs, reward, done, info["bump"], info["phase"], info["pos"])

    obs, state = reset_batch(keys, params, CFG)
    (_, state), out = jax.lax.scan(body, (obs, state), (jnp.arange(STEPS), actions))
    return obs, state, out


def run_one(key, params, actions):
    def body(carry, inp):
        obs, state = carry
        t, action = inp
        obs, state, reward, done, info = step(step_key(key, t), state, action, params, CFG)
        return (obs, state), (obs, reward, done, info["bump"], info["phase"], info["pos"])

    obs, state = reset(key, params, CFG)
    (_, state), out = jax.lax.scan(body, (obs, state), (jnp.arange(STEPS), actions))
    return obs, state, out


batched = jax.jit(run_batched, static_argnames="shared")
one = jax.jit(run_one)


def mixed_params() -> EnvParams:
    schedules = [make_params(CFG, s).schedule for s in ("ss", "os", "any", ["ss", "os"])]
    return EnvParams(schedule=jnp.stack(schedules))


def assert_same(batch_out, single_outs) -> None:
    for i, single in enumerate(single_outs):
        for b_leaf, s_leaf in zip(jax.tree.leaves(batch_out), jax.tree.leaves(single), strict=True):
            b_leaf = np.asarray(b_leaf)
            # Leaves of the scan outputs are (STEPS, B, ...); of obs/state, (B, ...).
            b_i = b_leaf[:, i] if b_leaf.shape[:1] == (STEPS,) and b_leaf.ndim > 1 else b_leaf[i]
            np.testing.assert_allclose(b_i, np.asarray(s_leaf), rtol=0, atol=1e-6)


def test_batched_with_one_key_per_robot_equals_stepping_each_alone() -> None:
    keys = jax.random.split(jax.random.key(3), B)
    params, actions = mixed_params(), random_actions(0)
    out = batched(keys, params, actions, shared=False)
    singles = [
        one(keys[i], EnvParams(schedule=params.schedule[i]), actions[:, i]) for i in range(B)
    ]
    assert_same(out, singles)


def test_batched_with_a_shared_key_equals_stepping_each_alone() -> None:
    key = jax.random.key(4)
    params, actions = mixed_params(), random_actions(1)
    obs, state, out = batched(key, params, actions, shared=True)
    singles = [one(key, EnvParams(schedule=params.schedule[i]), actions[:, i]) for i in range(B)]
    assert_same((obs, state, out), singles)
    # Common random numbers: every robot got the same cue order and start jitter.
    assert (np.asarray(state.cue_sides) == np.asarray(state.cue_sides)[0]).all()
    assert (np.asarray(state.start_poses) == np.asarray(state.start_poses)[0]).all()


def test_a_nan_action_never_corrupts_the_state() -> None:
    keys = jax.random.split(jax.random.key(5), B)
    nan_actions = jnp.full((STEPS, B, 2), jnp.nan)
    obs, state, out = batched(keys, mixed_params(), nan_actions, shared=False)
    for leaf in jax.tree.leaves((obs, state, out)):
        assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
    # NaN is a stopped wheel: the robots stay at their (last) pair start poses.
    np.testing.assert_array_equal(np.asarray(state.pos), np.asarray(state.start_poses)[:, -1, :2])


def test_an_action_of_the_wrong_shape_or_type_is_refused_at_trace_time() -> None:
    """Two real wheel speeds, or one line naming the shape: a third speed would be dropped
    and a single one broadcast to both wheels otherwise."""
    import pytest

    from hcce.world import ActionError

    params = make_params(CFG, "os")
    key = jax.random.key(0)
    _, state = reset(key, params, CFG)
    jitted = jax.jit(lambda s, a: step(key, s, a, params, CFG)[2])
    assert float(jitted(state, jnp.array([0.1, 0.1]))) == 0.0
    for action, message in [
        ([0.1, 0.1, 0.1], "shape (2,), got shape (3,)"),
        ([0.1], "shape (2,), got shape (1,)"),
        ([], "shape (2,), got shape (0,)"),
        (np.array([0.1 + 1j, 0.1]), "real wheel speeds (m/s), got dtype complex"),
    ]:
        with pytest.raises(ActionError) as err:
            jitted(state, jnp.asarray(action))
        assert message in str(err.value)
    states = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    batch_params = jax.tree.map(lambda x: jnp.stack([x, x]), params)
    with pytest.raises(ActionError, match="got shape"):
        step_batch(key, states, jnp.zeros((2, 3)), batch_params, CFG)
