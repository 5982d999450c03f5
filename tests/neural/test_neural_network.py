"""The batched JAX network step against the NumPy/float64 reference, and hand-computed cases
(docs/model.md §3.1, §3.5): radius 0, per-link means, inactive terminals, readout, recompilation."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from neural_cases import SMALL, assert_state_matches, one, random_genomes, random_state
from neural_cases import to_reference_state as to_ref

from hcce.neural import reference
from hcce.neural.genome import decode_cortical
from hcce.neural.network import NetworkState, init_state, motor_command, simulate, step
from hcce.neural.params import build_params
from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec, SensorSpec

RULES = np.arange(10)
step_jit = jax.jit(step)
simulate_jit = jax.jit(simulate)


@pytest.mark.parametrize("radius", [None, 0.0, 1.0], ids=["random", "zero", "max"])
def test_one_step_float32_matches_reference(radius) -> None:
    rng = np.random.default_rng(1)
    radii = None if radius is None else np.full(10, radius)
    genomes = random_genomes(SMALL, 10, rng, rule=RULES, radius=radii)
    params = build_params(SMALL, genomes)
    state = random_state(params, rng)
    sensors = jnp.asarray(rng.random((10, SMALL.n_sensor_inputs)), jnp.float32)
    lesion = jnp.asarray(np.eye(10, 2)[:, ::-1], jnp.float32)  # assembly 0 silences M
    new = step_jit(params, state, sensors, lesion)
    for b in range(10):
        net = reference.build(SMALL, one(genomes, b))
        ref = reference.step(net, to_ref(net, state, b), np.asarray(sensors[b]), lesion[b])
        assert_state_matches(net, ref, new, b, rtol=1e-5, atol=1e-6)


def test_hundred_steps_x64_match_reference() -> None:
    rng = np.random.default_rng(2)
    b, steps = 10, 100
    genomes = random_genomes(SMALL, b, rng, rule=RULES)
    sensors = rng.random((steps, b, SMALL.n_sensor_inputs))
    with jax.enable_x64(True):
        params = build_params(SMALL, genomes, dtype=jnp.float64)
        state = random_state(params, rng, jnp.float64)
        final, motors = jax.jit(simulate)(params, state, jnp.asarray(sensors))
        final, motors = jax.device_get((final, motors))
    for k in range(b):
        net = reference.build(SMALL, one(genomes, k))
        ref = to_ref(net, state, k)
        for t in range(steps):
            ref = reference.step(net, ref, sensors[t, k])
            np.testing.assert_allclose(motors[t, k], reference.motor(net, ref), 1e-5, 1e-6)
        assert_state_matches(net, ref, final, k, rtol=1e-5, atol=1e-6)


def test_reference_comparison_can_fail() -> None:
    """A fast path that averaged over all afferent terminals at once would be caught."""
    rng = np.random.default_rng(3)
    genomes = random_genomes(SMALL, 1, rng, rule=[1], radius=[1.0])
    params = build_params(SMALL, genomes)
    coef = np.asarray(params.agents["P"].coef[0])
    gain = decode_cortical(genomes["P"]).gain[0, 0]
    mask = coef != 0
    pooled = jnp.asarray(gain * mask / np.maximum(mask.sum(-1, keepdims=True), 1), jnp.float32)
    p_agent = dataclasses.replace(params.agents["P"], coef=(pooled, *params.agents["P"].coef[1:]))
    broken = dataclasses.replace(params, agents={**params.agents, "P": p_agent})
    state = random_state(params, rng)
    sensors = jnp.asarray(rng.random((1, SMALL.n_sensor_inputs)), jnp.float32)
    new = step_jit(broken, state, sensors)
    net = reference.build(SMALL, one(genomes, 0))
    ref = reference.step(net, to_ref(net, state, 0), np.asarray(sensors[0]))
    with pytest.raises(AssertionError):
        assert_state_matches(net, ref, new, 0, rtol=1e-5, atol=1e-6)


def _single_agent_spec(links):
    return NetworkSpec(
        agents=(AgentSpec("T", (3, 3), (2, 2)), AgentSpec("S", (2, 2), (1, 1))),
        sensors=(SensorSpec("s1", 5),),
        links=links,
    )


def test_radius_zero_set_has_no_synapses_and_no_drive() -> None:
    rng = np.random.default_rng(4)
    spec = _single_agent_spec((LinkSpec("s1", "T"),))
    genomes = random_genomes(spec, 1, rng, radius=[0.7])
    genomes["T"][:, 0] = 0.0  # A->E radius 0
    params = build_params(spec, genomes)
    assert not np.any(params.agents["T"].coef[0])
    assert np.any(params.agents["T"].coef[3])  # A->I still connected
    state = init_state(params)
    outs = [step_jit(params, state, jnp.full((1, 5), v, jnp.float32)) for v in (0.0, 1.0)]
    a_e = [np.asarray(o.activations["T"][0]) for o in outs]
    np.testing.assert_array_equal(a_e[0], a_e[1])  # E ignores the afferent input
    assert not np.allclose(outs[0].activations["T"][1], outs[1].activations["T"][1])


def test_adding_a_link_keeps_the_drive_of_the_others() -> None:
    rng = np.random.default_rng(5)
    old = _single_agent_spec((LinkSpec("s1", "T"),))
    new = _single_agent_spec((LinkSpec("s1", "T"), LinkSpec("S", "T")))
    genomes = random_genomes(new, 1, rng, radius=[1.0])
    p_old = build_params(old, {k: v for k, v in genomes.items() if k != "S->T"})
    p_new = build_params(new, genomes)
    for s in (0, 3):  # afferent sets onto E and onto I: the old link's columns are unchanged
        np.testing.assert_array_equal(p_old.agents["T"].coef[s], p_new.agents["T"].coef[s][..., :5])
        assert np.any(p_new.agents["T"].coef[s][..., 5:])
    sensors = jnp.asarray(rng.random((1, 5)), jnp.float32)
    a_old = step_jit(p_old, init_state(p_old), sensors).activations["T"]
    a_new = step_jit(p_new, init_state(p_new), sensors).activations["T"]  # S is silent at t=0
    np.testing.assert_allclose(a_old[0], a_new[0], rtol=1e-6)


def test_inactive_terminals_have_no_synapses() -> None:
    genomes = random_genomes(SMALL, 4, np.random.default_rng(6), radius=np.ones(4))
    params = build_params(SMALL, genomes)
    for agent, offsets in (("P", (0, 4)), ("M", (0, 3))):  # first terminal of each link is off
        for s in (0, 3):
            for col in offsets:
                assert not np.any(params.agents[agent].coef[s][..., col])


def test_motor_readout_by_hand() -> None:
    spec = NetworkSpec(agents=(AgentSpec("SC", (3, 2), (1, 1)),), links=(), motor="SC")
    params = build_params(spec, {"SC": np.full((1, 36), 0.5)})
    # grid 3x2: columns x = 1/6, 1/2, 5/6 (the middle one is right), rows y = 1/4 (bwd), 3/4
    a_e = jnp.asarray([[0.1, 0.2, 0.3, 0.9, 0.5, 0.7]], jnp.float32)  # row-major, bottom first
    state = NetworkState({"SC": (a_e, jnp.zeros((1, 1)))}, init_state(params).weights)
    v = np.asarray(motor_command(params, state))
    vmax = spec.config.v_max
    np.testing.assert_allclose(v[0], [vmax * (0.9 - 0.1), vmax * (0.6 - 0.25)], rtol=1e-6)
    assert np.all(motor_command(params, init_state(params)) == 0)  # an idle network stops


def test_second_call_with_new_params_compiles_nothing() -> None:
    rng = np.random.default_rng(7)
    fn = jax.jit(simulate)
    seq = jnp.asarray(rng.random((5, 3, SMALL.n_sensor_inputs)), jnp.float32)
    sizes = []
    for _ in range(3):
        params = build_params(SMALL, random_genomes(SMALL, 3, rng))
        jax.block_until_ready(fn(params, init_state(params), seq))
        sizes.append(fn._cache_size())  # jit caches are shared per function: count new entries
    assert sizes[1] == sizes[2] == sizes[0]
    jax.block_until_ready(fn(params, init_state(params), seq[:4]))  # the guard can fail
    assert fn._cache_size() == sizes[0] + 1


def test_learning_off_keeps_weights_and_activations() -> None:
    rng = np.random.default_rng(8)
    params = build_params(SMALL, random_genomes(SMALL, 3, rng, rule=[1, 4, 8]))
    state = random_state(params, rng)
    sensors = jnp.asarray(rng.random((3, SMALL.n_sensor_inputs)), jnp.float32)
    fixed = step(params, state, sensors, learn=False)
    plastic = step(params, state, sensors)
    for name in ("P", "M"):
        for a, b in zip(fixed.activations[name], plastic.activations[name], strict=True):
            np.testing.assert_array_equal(a, b)
        for w_fixed, w_old in zip(fixed.weights[name], state.weights[name], strict=True):
            np.testing.assert_array_equal(w_fixed, w_old)
        before, after = state.weights[name], plastic.weights[name]
        moved = [not np.allclose(before[s], after[s]) for s in range(6)]
        assert any(moved)
