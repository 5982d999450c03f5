"""The batched, synchronous network step with plasticity (docs/model.md §3.1, §3.2, §3.5).

For target ``n`` of population P:
    h_n      = sum_s sum_j C_s[n, j] w_nj x_j            (C folds sign, gain, mask, link mean)
    a_n(t+1) = a_n(t) + alpha_P (-a_n(t) + sigmoid(beta_P (h_n - theta_P)))
    w_nj    <- clip(w_nj + eta_s dw_rule(x_j(t), y_n(t+1), w_nj), 0, 1)
All sources are read at time t. Sensor arrays are sources whose outputs are the readings.
A silenced (lesioned) agent's excitatory outputs read as 0 everywhere, its own recurrent
synapses and the motor readout included; its activations and weights still evolve.

``step`` and ``motor_command`` take B assemblies at once (written for one and ``vmap``-ed);
``simulate`` is a ``lax.scan`` of ``step`` over a sequence of sensor readings.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural.genome import SYNAPSE_SETS
from hcce.neural.geometry import grid_positions
from hcce.neural.ordered import ordered_matvec
from hcce.neural.params import AgentParams, NetworkParams
from hcce.neural.rules import dw_from_coefficients
from hcce.neural.spec import NetworkSpec


@dataclass(frozen=True)
class NetworkState:
    """Activations ``(a_E [B, n_E], a_I [B, n_I])`` and the six weight blocks per agent."""

    activations: dict[str, tuple[jax.Array, jax.Array]]
    weights: dict[str, tuple[jax.Array, ...]]


jax.tree_util.register_dataclass(
    NetworkState, data_fields=["activations", "weights"], meta_fields=[]
)


def init_state(params: NetworkParams) -> NetworkState:
    """Fresh lifetime: activations 0, every weight of set s at that set's w0."""
    activations, weights = {}, {}
    for agent in params.spec.agents:
        p = params.agents[agent.name]
        b, dtype = p.w0.shape[0], p.w0.dtype
        activations[agent.name] = (
            jnp.zeros((b, agent.n_e), dtype),
            jnp.zeros((b, agent.n_i), dtype),
        )
        weights[agent.name] = tuple(
            jnp.broadcast_to(p.w0[:, s, None, None], c.shape) for s, c in enumerate(p.coef)
        )
    return NetworkState(activations=activations, weights=weights)


def excitatory_outputs(spec: NetworkSpec, state: NetworkState, sensors, lesion=None):
    """Every link source's outputs, by name: agents' E activations (0 if silenced) and the
    sensor readings (``sensors [..., n_sensor_inputs]`` split in spec order)."""
    outputs = {}
    for index, agent in enumerate(spec.agents):
        a_e = state.activations[agent.name][0]
        outputs[agent.name] = a_e if lesion is None else a_e * (1 - lesion[..., index, None])
    start = 0
    for sensor in spec.sensors:
        outputs[sensor.name] = sensors[..., start : start + sensor.size]
        start += sensor.size
    return outputs


def _agent_step(p: AgentParams, a, weights, pre, learn: bool):
    """One agent, one assembly. ``pre`` maps source A/E/I to presynaptic outputs at t."""
    drive = {"E": 0.0, "I": 0.0}
    for s, (src, tgt) in enumerate(SYNAPSE_SETS):
        drive[tgt] = drive[tgt] + (p.coef[s] * weights[s]) @ pre[src]
    new_a = []
    for k, pop in enumerate(("E", "I")):
        target = jax.nn.sigmoid(p.beta[k] * (drive[pop] - p.theta[k]))
        new_a.append(a[k] + p.alpha[k] * (target - a[k]))
    if not learn:
        return tuple(new_a), weights
    post = {"E": new_a[0], "I": new_a[1]}
    new_w = []
    for s, (src, tgt) in enumerate(SYNAPSE_SETS):
        x, y, w = pre[src][None, :], post[tgt][:, None], weights[s]
        dw = dw_from_coefficients(p.rule_coef[s], p.rule_sel[s], x, y, w)
        new_w.append(jnp.clip(w + p.eta[s] * dw, 0.0, 1.0))
    return tuple(new_a), tuple(new_w)


def _step_one(params: NetworkParams, state: NetworkState, sensors, lesion, learn: bool):
    spec = params.spec
    outputs = excitatory_outputs(spec, state, sensors, lesion)
    activations, weights = {}, {}
    for agent in spec.agents:
        links = spec.links_onto(agent.name)
        afferent = [outputs[link.source] for link in links]
        a = state.activations[agent.name]
        pre = {
            "A": jnp.concatenate(afferent) if afferent else jnp.zeros(0, a[0].dtype),
            "E": outputs[agent.name],
            "I": a[1],
        }
        activations[agent.name], weights[agent.name] = _agent_step(
            params.agents[agent.name], a, state.weights[agent.name], pre, learn
        )
    return NetworkState(activations=activations, weights=weights)


def step(
    params: NetworkParams, state: NetworkState, sensors, lesion=None, *, learn: bool = True
) -> NetworkState:
    """One synchronous step of B assemblies. ``sensors [B, n_sensor_inputs]`` are the readings
    at t; ``lesion [B, n_agents]`` (1 = silenced, spec agent order) is optional. ``learn``
    (a Python bool, static under jit) switches plasticity off, for analyses and benchmarks."""
    if lesion is None:
        return jax.vmap(partial(_step_one, lesion=None, learn=learn))(params, state, sensors)
    return jax.vmap(partial(_step_one, learn=learn))(params, state, sensors, lesion)


def _averaging(members: np.ndarray) -> np.ndarray:
    """Weights that average over ``members``; all 0 when the group is empty (mean of none)."""
    return members / max(members.sum(), 1)


def readout_weights(spec: NetworkSpec) -> np.ndarray:
    """``[2 wheels, 3, n_E]`` averaging weights over the motor agent's E neurons: per wheel the
    forward half, the backward half and the whole side.

    Left wheel: neurons with x < 0.5; right: the rest (an odd grid's middle column goes
    right). Forward: y >= 0.5; backward: y < 0.5.
    """
    if spec.motor is None:
        raise ValueError("the network declares no motor agent")
    pos = grid_positions(spec.agent(spec.motor).e_grid)
    left, fwd = pos[:, 0] < 0.5, pos[:, 1] >= 0.5
    return np.stack(
        [
            np.stack([_averaging(side & fwd), _averaging(side & ~fwd), _averaging(side)])
            for side in (left, ~left)
        ]
    )


def motor_from_activity(spec: NetworkSpec, a_e: jax.Array) -> jax.Array:
    """Wheel speeds ``[B, 2]`` (left, right) in m/s from the motor agent's E outputs (§3.5).

    ``push_pull``: ``v = v_max (mean(a_fwd) - mean(a_bwd))`` per side, so an idle network
    stops; ``mean``: ``v = v_max (2 mean(a_side) - 1)``.
    """
    groups = readout_weights(spec)
    v_max = spec.config.v_max
    # Ordered sums, not a matrix product: the same bits at every batch size (hcce.neural.ordered).
    if spec.config.readout == "push_pull":
        return ordered_matvec(v_max * a_e, groups[:, 0] - groups[:, 1])
    return v_max * (ordered_matvec(2 * a_e, groups[:, 2]) - 1)


def motor_from_motor_agent(spec: NetworkSpec, a_e: jax.Array, lesion=None) -> jax.Array:
    """Wheel speeds from the motor agent's E activations, its outputs 0 where it is silenced
    (the one place every brain path reads its motors through)."""
    if lesion is not None:
        index = [a.name for a in spec.agents].index(spec.motor)
        a_e = a_e * (1 - lesion[..., index, None])
    return motor_from_activity(spec, a_e)


def motor_command(params: NetworkParams, state: NetworkState, lesion=None) -> jax.Array:
    """Wheel speeds ``[B, 2]`` from the motor agent's E outputs (0 where it is silenced)."""
    return motor_from_motor_agent(params.spec, state.activations[params.spec.motor][0], lesion)


def simulate(
    params: NetworkParams, state: NetworkState, sensor_seq, lesion=None, *, learn: bool = True
):
    """Run ``step`` over ``sensor_seq [T, B, n_sensor_inputs]``; returns the final state and
    the motor commands ``[T, B, 2]`` (empty if no motor agent)."""
    has_motor = params.spec.motor is not None

    def body(st, sensors):
        st = step(params, st, sensors, lesion, learn=learn)
        out = motor_command(params, st, lesion) if has_motor else jnp.zeros(0)
        return st, out

    return jax.lax.scan(body, state, sensor_seq)
