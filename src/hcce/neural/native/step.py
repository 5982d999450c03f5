"""The native brain step as JAX functions: lane layout, FFI call, conversions.

Assemblies are the innermost (SIMD) axis: every buffer is ``[groups, items, lanes]`` with
B padded up to a multiple of the kernel's lane width (padding lanes have all constants 0).
Per agent, ``consts`` holds the rows ``[n_post][n_pre]`` of folded constants C (rows: E then
I targets; columns: afferent terminals, E, I), then 9 values per synapse set (eta, five rule
coefficients, three selectors), then alpha, beta, theta of E and I; ``weights`` holds the
rows of W in the same layout. The same model as ``hcce.neural.network``: a test proves the
two agree with each other and with the reference.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural.native.build import TARGET, lanes, load
from hcce.neural.network import NetworkState, init_state, motor_from_motor_agent
from hcce.neural.params import NetworkParams
from hcce.neural.spec import NetworkSpec


@dataclass(frozen=True)
class LaneLayout:
    """Static description of the lane buffers (hashable: part of the pytree structure)."""

    batch: int
    lanes: int
    groups: int
    agent_meta: tuple[int, ...]  # per agent: n_e, n_i, n_a, c_off, w_off, act_off, link0, n_links
    link_meta: tuple[int, ...]  # per afferent link: offset in the outputs vector, size
    n_const: int
    n_weights: int
    n_acts: int


def lane_layout(spec: NetworkSpec, batch: int, n_lanes: int) -> LaneLayout:
    out_offset, start = {}, 0
    for agent in spec.agents:
        out_offset[agent.name], start = start, start + agent.n_e
    for sensor in spec.sensors:
        out_offset[sensor.name], start = start, start + sensor.size
    agent_meta, link_meta = [], []
    c_off = w_off = act_off = 0
    for agent in spec.agents:
        links = spec.links_onto(agent.name)
        n_a = sum(spec.source_size(lk.source) for lk in links)
        n_post, n_pre = agent.n_e + agent.n_i, n_a + agent.n_e + agent.n_i
        agent_meta += [agent.n_e, agent.n_i, n_a, c_off, w_off, act_off, len(link_meta) // 2]
        agent_meta.append(len(links))
        for lk in links:
            link_meta += [out_offset[lk.source], spec.source_size(lk.source)]
        c_off += n_post * n_pre + 6 * 9 + 2 * 3
        w_off += n_post * n_pre
        act_off += n_post
    groups = -(-batch // n_lanes)
    return LaneLayout(
        batch, n_lanes, groups, tuple(agent_meta), tuple(link_meta), c_off, w_off, act_off
    )


@dataclass(frozen=True)
class NativeParams:
    consts: jax.Array  # [groups, n_const, lanes] float32
    cols: jax.Array  # [groups, n_weights] int32: per row, active columns first, ascending
    counts: jax.Array  # [groups, n_acts] int32: active columns per row
    layout: LaneLayout
    spec: NetworkSpec


@dataclass(frozen=True)
class NativeState:
    weights: jax.Array  # [groups, n_weights, LANES]
    acts: jax.Array  # [groups, n_acts, LANES]


jax.tree_util.register_dataclass(NativeParams, ["consts", "cols", "counts"], ["layout", "spec"])
jax.tree_util.register_dataclass(NativeState, ["weights", "acts"], [])


def to_lanes(x: jax.Array, layout: LaneLayout) -> jax.Array:
    """``[B, n] -> [groups, n, lanes]``, padding the batch with zeros."""
    pad = layout.groups * layout.lanes - x.shape[0]
    x = jnp.pad(x, ((0, pad), (0, 0)))
    return x.reshape(layout.groups, layout.lanes, x.shape[1]).transpose(0, 2, 1)


def from_lanes(x: jax.Array, batch: int) -> jax.Array:
    """``[groups, n, lanes] -> [B, n]``."""
    return x.transpose(0, 2, 1).reshape(-1, x.shape[1])[:batch]


def _rows(blocks) -> jax.Array:
    """Six set blocks ``[B, n_P, n_src]`` -> one agent's rows, flattened ``[B, n_post * n_pre]``."""
    top = jnp.concatenate(blocks[:3], axis=-1)
    bottom = jnp.concatenate(blocks[3:], axis=-1)
    rows = jnp.concatenate([top, bottom], axis=-2)
    return rows.reshape(rows.shape[0], -1)


def _active_columns(rows: jax.Array, layout: LaneLayout, n_post: int):
    """Per lane group and row, the columns whose constant is non-zero in some lane (first,
    ascending) and how many: the kernel reads and learns only those."""
    lanes = to_lanes(rows, layout).reshape(layout.groups, n_post, -1, layout.lanes)
    active = jnp.any(lanes != 0, axis=-1)
    order = jnp.argsort(~active, axis=-1, stable=True).astype(jnp.int32)
    return order.reshape(layout.groups, -1), active.sum(-1).astype(jnp.int32)


def native_params(params: NetworkParams, n_lanes: int | None = None) -> NativeParams:
    """The lane layout of ``params``; ``n_lanes`` defaults to the loaded kernel's width."""
    spec = params.spec
    batch = next(iter(params.agents.values())).w0.shape[0]
    layout = lane_layout(spec, batch, n_lanes or lanes())
    parts, cols, counts = [], [], []
    for agent in spec.agents:
        p = params.agents[agent.name]
        rows = _rows(p.coef).astype(jnp.float32)
        sets = jnp.concatenate([p.eta[..., None], p.rule_coef, p.rule_sel], axis=-1)
        pops = jnp.stack([p.alpha, p.beta, p.theta], axis=-1)
        parts += [rows, sets.reshape(batch, -1), pops.reshape(batch, -1)]
        order, count = _active_columns(rows, layout, agent.n_e + agent.n_i)
        cols.append(order)
        counts.append(count)
    consts = to_lanes(jnp.concatenate(parts, axis=-1).astype(jnp.float32), layout)
    return NativeParams(
        consts=consts,
        cols=jnp.concatenate(cols, axis=-1),
        counts=jnp.concatenate(counts, axis=-1),
        layout=layout,
        spec=spec,
    )


def to_native_state(nparams: NativeParams, state: NetworkState) -> NativeState:
    spec, layout = nparams.spec, nparams.layout
    weights = jnp.concatenate([_rows(state.weights[a.name]) for a in spec.agents], axis=-1)
    acts = jnp.concatenate(
        [jnp.concatenate(state.activations[a.name], -1) for a in spec.agents], -1
    )
    return NativeState(
        weights=to_lanes(weights.astype(jnp.float32), layout),
        acts=to_lanes(acts.astype(jnp.float32), layout),
    )


def native_init(nparams: NativeParams, params: NetworkParams) -> NativeState:
    """Fresh lifetime (activations 0, weights at w0) in the lane layout."""
    return to_native_state(nparams, init_state(params))


def _agent_meta(layout: LaneLayout, index: int) -> tuple[int, ...]:
    return layout.agent_meta[8 * index : 8 * index + 8]


def to_network_state(nparams: NativeParams, nstate: NativeState) -> NetworkState:
    """The lane state back in the pure-JAX path's layout (for tests, measures, inspection)."""
    layout = nparams.layout
    weights = from_lanes(nstate.weights, layout.batch)
    acts = from_lanes(nstate.acts, layout.batch)
    activations, blocks = {}, {}
    for index, agent in enumerate(nparams.spec.agents):
        n_e, n_i, n_a, _, w_off, act_off, _, _ = _agent_meta(layout, index)
        n_post, n_pre = n_e + n_i, n_a + n_e + n_i
        activations[agent.name] = (
            acts[:, act_off : act_off + n_e],
            acts[:, act_off + n_e : act_off + n_post],
        )
        rows = weights[:, w_off : w_off + n_post * n_pre].reshape(-1, n_post, n_pre)
        cuts = (0, n_a, n_a + n_e, n_pre)
        blocks[agent.name] = tuple(
            rows[:, r0:r1, cuts[k] : cuts[k + 1]]
            for r0, r1 in ((0, n_e), (n_e, n_post))
            for k in range(3)
        )
    return NetworkState(activations=activations, weights=blocks)


def default_threads() -> int:
    env = os.environ.get("HCCE_THREADS")
    if env:
        return max(1, int(env))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def native_step(
    nparams: NativeParams,
    nstate: NativeState,
    sensors: jax.Array,
    lesion: jax.Array | None = None,
    *,
    learn: bool = True,
    threads: int | None = None,
) -> NativeState:
    """One synchronous step of all B assemblies through the C++ kernel, the same model as
    :func:`hcce.neural.network.step`. ``sensors [B, n_sensor_inputs]``, ``lesion [B, n_agents]``.
    """
    load()
    layout = nparams.layout
    n_agents = len(nparams.spec.agents)
    if lesion is None:
        lesion = jnp.zeros((layout.batch, n_agents), jnp.float32)
    call = jax.ffi.ffi_call(
        TARGET,
        (
            jax.ShapeDtypeStruct(nstate.weights.shape, jnp.float32),
            jax.ShapeDtypeStruct(nstate.acts.shape, jnp.float32),
        ),
        input_output_aliases={3: 0, 4: 1},
    )
    weights, acts = call(
        nparams.consts,
        nparams.cols,
        nparams.counts,
        nstate.weights,
        nstate.acts,
        to_lanes(sensors.astype(jnp.float32), layout),
        to_lanes(lesion.astype(jnp.float32), layout),
        agent_meta=np.asarray(layout.agent_meta, np.int64),
        link_meta=np.asarray(layout.link_meta, np.int64),
        learn=np.int64(learn),
        threads=np.int64(threads or default_threads()),
    )
    return NativeState(weights=weights, acts=acts)


def native_outputs(nparams: NativeParams, nstate: NativeState, agent: str) -> jax.Array:
    """Excitatory activations ``[B, n_E]`` of one agent (no lesion applied)."""
    names = [a.name for a in nparams.spec.agents]
    n_e, _, _, _, _, act_off, _, _ = _agent_meta(nparams.layout, names.index(agent))
    return from_lanes(nstate.acts[:, act_off : act_off + n_e], nparams.layout.batch)


def native_outputs_many(
    nparams: NativeParams, nstate: NativeState, agents: tuple[str, ...]
) -> dict[str, jax.Array]:
    """:func:`native_outputs` of several agents with one lane-to-batch transpose."""
    names = [a.name for a in nparams.spec.agents]
    parts, spans, start = [], {}, 0
    for agent in agents:
        n_e, _, _, _, _, act_off, _, _ = _agent_meta(nparams.layout, names.index(agent))
        parts.append(nstate.acts[:, act_off : act_off + n_e])
        spans[agent] = (start, start + n_e)
        start += n_e
    flat = from_lanes(jnp.concatenate(parts, axis=1), nparams.layout.batch)
    return {agent: flat[:, a:b] for agent, (a, b) in spans.items()}


def native_motor(nparams: NativeParams, nstate: NativeState, lesion=None) -> jax.Array:
    """Wheel speeds ``[B, 2]``, as :func:`hcce.neural.network.motor_command`."""
    spec = nparams.spec
    return motor_from_motor_agent(spec, native_outputs(nparams, nstate, spec.motor), lesion)


def native_simulate(
    nparams: NativeParams,
    nstate: NativeState,
    sensor_seq,
    lesion=None,
    *,
    learn: bool = True,
    threads: int | None = None,
):
    """``lax.scan`` of :func:`native_step` over ``sensor_seq [T, B, n]``; returns the final
    state and the motor commands ``[T, B, 2]``, as :func:`hcce.neural.network.simulate`."""
    has_motor = nparams.spec.motor is not None

    def body(st, sensors):
        st = native_step(nparams, st, sensors, lesion, learn=learn, threads=threads)
        out = native_motor(nparams, st, lesion) if has_motor else jnp.zeros(0)
        return st, out

    return jax.lax.scan(body, nstate, sensor_seq)
