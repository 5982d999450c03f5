"""Shared small networks and state converters for the neural tests."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural import reference
from hcce.neural.network import NetworkState
from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec, SensorSpec

# Two agents with a recurrent loop, two links onto one agent, a sensor array, odd grids.
SMALL = NetworkSpec(
    agents=(AgentSpec("P", (3, 2), (2, 1)), AgentSpec("M", (3, 3), (1, 2))),
    sensors=(SensorSpec("s1", 4), SensorSpec("s2", 3)),
    links=(LinkSpec("s1", "P"), LinkSpec("M", "P"), LinkSpec("s2", "M"), LinkSpec("P", "M")),
    motor="M",
)


def random_genomes(spec, b, rng, rule=None, radius=None):
    """Random genomes; ``rule``/``radius`` given as a per-assembly array force every set's
    rule gene to the middle of that rule's bin / every radius gene to that value."""
    genomes = {name: rng.random((b, n)) for name, n in spec.genome_lengths().items()}
    # Link genes mostly on the plane, so most terminals are active.
    for link in spec.links:
        genomes[link.name] = rng.uniform(0.1, 0.9, (b, genomes[link.name].shape[1]))
        genomes[link.name][:, 0] = 0.0  # first terminal x = -0.25: always inactive
    for agent in spec.agents:
        g = genomes[agent.name]
        if rule is not None:
            g[:, 6:30:4] = ((np.asarray(rule) + 0.5) / 10)[:, None]
        if radius is not None:
            g[:, 0:6] = np.asarray(radius)[:, None]
        g[:, 30] = rng.uniform(0.3, 1.0, b)  # alpha high enough that a step moves things
    return genomes


def one(genomes, b):
    return {name: g[b] for name, g in genomes.items()}


def random_state(params, rng, dtype=jnp.float32) -> NetworkState:
    acts, weights = {}, {}
    for agent in params.spec.agents:
        p = params.agents[agent.name]
        b = p.w0.shape[0]
        acts[agent.name] = (
            jnp.asarray(rng.random((b, agent.n_e)), dtype),
            jnp.asarray(rng.random((b, agent.n_i)), dtype),
        )
        weights[agent.name] = tuple(jnp.asarray(rng.random(c.shape), dtype) for c in p.coef)
    return NetworkState(activations=acts, weights=weights)


def to_reference_state(net, state: NetworkState, b: int) -> dict:
    """The fast-path state of assembly b in the reference's format (existing synapses only)."""
    ref = reference.init(net)
    for ag in net.agents:
        a_e, a_i = state.activations[ag.name]
        ref[ag.name]["E"] = [float(v) for v in np.asarray(a_e[b])]
        ref[ag.name]["I"] = [float(v) for v in np.asarray(a_i[b])]
        offsets = np.cumsum([0] + [n for _, n in ag.afferent])
        blocks = [np.asarray(w[b]) for w in state.weights[ag.name]]
        for s, n, link, j in ref[ag.name]["w"]:
            col = (offsets[link] if reference.SETS[s][0] == "A" else 0) + j
            ref[ag.name]["w"][(s, n, link, j)] = float(blocks[s][n, col])
    return ref


def assert_state_matches(net, ref_state, state: NetworkState, b: int, rtol, atol):
    for ag in net.agents:
        a_e, a_i = state.activations[ag.name]
        np.testing.assert_allclose(np.asarray(a_e[b]), ref_state[ag.name]["E"], rtol, atol)
        np.testing.assert_allclose(np.asarray(a_i[b]), ref_state[ag.name]["I"], rtol, atol)
        for s, w in enumerate(state.weights[ag.name]):
            dense = reference.dense_weights(net, ref_state, ag.name, s, w.shape[-1])
            have = ~np.isnan(dense)
            np.testing.assert_allclose(np.asarray(w[b])[have], dense[have], rtol, atol)


def shared_genomes(spec, b, rng):
    """Four groups as an epoch's coverage batch has them: one genome in the first, another
    in the second and third with the third's M->P link varying, all different in the last
    (rules too: the tile path)."""
    base = random_genomes(spec, 2, rng)
    pick = np.minimum(np.arange(b) * 4 // b, 1)
    genomes = {name: g[pick].copy() for name, g in base.items()}
    varied = random_genomes(spec, b, rng, rule=np.arange(b) % 10)
    genomes["M->P"][b // 2 :] = varied["M->P"][b // 2 :]
    for name, g in genomes.items():
        g[3 * b // 4 :] = varied[name][3 * b // 4 :]
    return genomes


@functools.cache
def _simulate():
    from hcce.neural.native import native_simulate

    return jax.jit(native_simulate, static_argnames="build")


def native_lifetime(nparams, params, seq, lesion, build=None):
    """A lifetime through the kernel (``build``: which one; default the process's): the
    final state in the network layout and the motors at every step."""
    from hcce.neural.native import native_init, to_network_state

    final, motors = _simulate()(nparams, native_init(nparams, params), seq, lesion, build=build)
    return to_network_state(nparams, final), np.asarray(motors)


def assert_identical_lifetimes(params, first, second) -> None:
    """Two lifetimes (:func:`native_lifetime`) bit for bit: motors at every step, final
    activations and the weights of every live synapse."""
    np.testing.assert_array_equal(first[1], second[1])
    for name, agent in params.agents.items():
        for a, c in zip(first[0].activations[name], second[0].activations[name], strict=True):
            np.testing.assert_array_equal(a, c)
        for s, coef in enumerate(agent.coef):
            live = np.asarray(coef) != 0
            w_first, w_second = (np.asarray(x[0].weights[name][s])[live] for x in (first, second))
            np.testing.assert_array_equal(w_first, w_second)


def assert_same_lifetime(params, layouts, seq, lesion, build=None):
    """Two layouts of ``params`` live the same lifetime bit for bit. Returns the first
    layout's final state (network layout) and motors."""
    first, second = (native_lifetime(n, params, seq, lesion, build) for n in layouts)
    assert_identical_lifetimes(params, first, second)
    return first
