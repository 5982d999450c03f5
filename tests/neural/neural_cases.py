"""Shared small networks and state converters for the neural tests."""

from __future__ import annotations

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
