"""The native C++ brain step (XLA FFI) against the pure-JAX step and the NumPy reference.

Skipped, with the reason, only where the kernel cannot be built (no C++ compiler)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from neural_cases import (
    SMALL,
    assert_same_lifetime,
    assert_state_matches,
    one,
    random_genomes,
    random_state,
    shared_genomes,
)
from neural_cases import to_reference_state as to_ref

from hcce.neural import reference
from hcce.neural.native import (
    available,
    native_init,
    native_motor,
    native_params,
    native_params_reference,
    native_simulate,
    native_step,
    to_native_state,
    to_network_state,
)
from hcce.neural.network import init_state, motor_command, simulate, step
from hcce.neural.params import build_params

OK, WHY = available()
pytestmark = pytest.mark.skipif(not OK, reason=f"native kernel unavailable: {WHY}")
B = 21  # not a multiple of any lane width: the last group is padded


def _setup(seed, radius=None, b=B, vector=None):
    rng = np.random.default_rng(seed)
    radii = None if radius is None else np.full(b, radius)
    genomes = random_genomes(SMALL, b, rng, rule=np.arange(b) % 10, radius=radii)
    params = build_params(SMALL, genomes)
    return rng, genomes, params, native_params(params, vector)


# Tiles of 4, 8 and 16 rows: SMALL's populations (6 and 9 E, 2 and 2 I) leave partial tiles.
@pytest.mark.parametrize(
    ("radius", "vector"),
    [(None, None), (0.0, None), (1.0, None), (None, 4), (None, 8), (None, 16), (1.0, 16)],
    ids=["random", "zero", "max", "random-4", "random-8", "random-16", "max-16"],
)
def test_one_step_matches_jax_and_reference(radius, vector) -> None:
    rng, genomes, params, nparams = _setup(10, radius, vector=vector)
    state = random_state(params, rng)
    sensors = jnp.asarray(rng.random((B, SMALL.n_sensor_inputs)), jnp.float32)
    lesion = jnp.asarray(rng.random((B, 2)) < 0.3, jnp.float32)
    fast = to_network_state(
        nparams, jax.jit(native_step)(nparams, to_native_state(nparams, state), sensors, lesion)
    )
    jax_state = step(params, state, sensors, lesion)
    for b in range(B):
        net = reference.build(SMALL, one(genomes, b))
        ref = reference.step(net, to_ref(net, state, b), np.asarray(sensors[b]), lesion[b])
        assert_state_matches(net, ref, fast, b, rtol=1e-5, atol=1e-6)
    for name in ("P", "M"):
        for a, n in zip(jax_state.activations[name], fast.activations[name], strict=True):
            np.testing.assert_allclose(a, n, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("vector", [4, 16])
def test_lifetime_matches_the_jax_path(vector) -> None:
    rng, _, params, nparams = _setup(11, vector=vector)
    seq = jnp.asarray(rng.random((200, B, SMALL.n_sensor_inputs)), jnp.float32)
    final_jax, motors_jax = jax.jit(simulate)(params, init_state(params), seq)
    final_nat, motors_nat = jax.jit(native_simulate)(nparams, native_init(nparams, params), seq)
    np.testing.assert_allclose(motors_nat, motors_jax, rtol=1e-4, atol=1e-5)
    assert np.abs(np.asarray(motors_jax)).max() > 1e-3  # the motors did something
    back = to_network_state(nparams, final_nat)
    for name in ("P", "M"):
        for s, (w_jax, w_nat) in enumerate(
            zip(final_jax.weights[name], back.weights[name], strict=True)
        ):
            live = np.asarray(params.agents[name].coef[s]) != 0
            np.testing.assert_allclose(np.asarray(w_nat)[live], np.asarray(w_jax)[live], 1e-4, 1e-5)


def _assert_round_trip(nparams, state) -> None:
    """The tile layout and back gives ``state`` exactly."""
    back = to_network_state(nparams, to_native_state(nparams, state))
    for name in ("P", "M"):
        for a, b in zip(state.activations[name], back.activations[name], strict=True):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(state.weights[name], back.weights[name], strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("vector", [4, 8, 16])
def test_layout_round_trip_and_motor(vector) -> None:
    rng, _, params, nparams = _setup(12, vector=vector)
    state = random_state(params, rng)
    _assert_round_trip(nparams, state)
    lesion = jnp.asarray(rng.random((B, 2)) < 0.5, jnp.float32)
    np.testing.assert_allclose(
        native_motor(nparams, to_native_state(nparams, state), lesion),
        motor_command(params, state, lesion),
        rtol=1e-6,
    )


def test_learning_off_and_no_recompilation() -> None:
    rng, _, params, nparams = _setup(13)
    nstate = to_native_state(nparams, random_state(params, rng))
    sensors = jnp.asarray(rng.random((B, SMALL.n_sensor_inputs)), jnp.float32)
    fixed = jax.jit(native_step, static_argnames="learn")(nparams, nstate, sensors, learn=False)
    np.testing.assert_array_equal(fixed.weights, nstate.weights)
    fn = jax.jit(native_simulate)
    seq = jnp.asarray(rng.random((3, B, SMALL.n_sensor_inputs)), jnp.float32)
    sizes = []
    for seed in (14, 15):
        _, _, p, n = _setup(seed)
        jax.block_until_ready(fn(n, native_init(n, p), seq))
        sizes.append(fn._cache_size())
    assert sizes[0] == sizes[1]


@pytest.mark.parametrize("vector", [4, 8, 16])
def test_group_path_layout_round_trip(vector) -> None:
    # The group path's layout (lanes = assemblies that share an agent's connectivity) packs
    # and unpacks exactly; that it lives the tile path's lifetime bit for bit, at every lane
    # width and build, is test_neural_builds.py's.
    b = 4 * vector
    rng = np.random.default_rng(16)
    params = build_params(SMALL, shared_genomes(SMALL, b, rng))
    grouped, tiled = native_params(params, vector), native_params(params, vector, groups=False)
    modes = np.asarray(grouped.modes)
    assert modes.any() and not modes.all()  # both paths run, in one step
    assert not np.asarray(tiled.modes).any()
    _assert_round_trip(grouped, random_state(params, rng))


@pytest.mark.parametrize("vector", [4, 8])
def test_rows_sorted_by_live_count_give_the_row_order_numbers(vector) -> None:
    # The tile path takes an agent's rows by live count: fewer slots read, and every row's
    # drive and update the same terms in the same order as in row order, so a lifetime gives
    # identical motors, activations and live weights either way (with the group path too, at
    # every lane width and build: test_neural_builds.py).
    rng, _, params, _ = _setup(17, vector=vector)
    sorted_, plain = (native_params(params, vector, sort_rows=s) for s in (True, False))
    order = np.asarray(sorted_.rows)
    assert (order != np.asarray(plain.rows)).any()
    meta = sorted_.layout.agent_meta
    for a in range(2):  # per assembly a permutation of each agent's E rows, and of its I rows
        n_e, n_i, act_off = meta[8 * a], meta[8 * a + 1], meta[8 * a + 5]
        rows_e, rows_i = -(-n_e // vector) * vector, -(-n_i // vector) * vector
        for lo, hi in ((0, rows_e), (rows_e, rows_e + rows_i)):
            block = np.sort(order[:, act_off + lo : act_off + hi], axis=-1)
            np.testing.assert_array_equal(block, np.broadcast_to(np.arange(lo, hi), block.shape))
    assert int(sorted_.counts.sum()) < int(plain.counts.sum())
    seq = jnp.asarray(rng.random((40, B, SMALL.n_sensor_inputs)), jnp.float32)
    lesion = jnp.asarray(rng.random((B, 2)) < 0.2, jnp.float32)
    assert_same_lifetime(params, (sorted_, plain), seq, lesion)
    _assert_round_trip(sorted_, random_state(params, rng))  # exact sorted too


@pytest.mark.parametrize("vector", [4, 8])
def test_packer_gives_the_reference_packing_bit_for_bit(vector) -> None:
    # The kernel library's packer (pack.cc) against the packing written in XLA's array
    # operations: every array equal, dtype included, for groups that take the group path and
    # groups that do not (shared genomes, the padded last group of random ones), rows sorted
    # or not, the group path on or off, and a covariance rule in one lane of a group (its
    # group keeps to the tile path).
    rng = np.random.default_rng(23)
    shared = shared_genomes(SMALL, 4 * vector + 3, rng)
    shared["P"][1, 6:30:4] = 0.45  # rule 4 in one lane of the first group
    cases = [build_params(SMALL, shared), _setup(24, vector=vector)[2]]
    flags = ({}, {"sort_rows": False}, {"groups": False})

    @jax.jit  # one program a case: the reference's many small operations compile once
    def both(params):
        return [
            (native_params(params, vector, **kw), native_params_reference(params, vector, **kw))
            for kw in flags
        ]

    for params in cases:
        for got, want in both(params):
            assert got.layout == want.layout
            for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    modes = np.asarray(native_params(cases[0], vector).modes)
    assert modes.any() and not modes.all()  # both paths packed
