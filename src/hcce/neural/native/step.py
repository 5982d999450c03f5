"""The native brain step as JAX functions: tile layout, packing, FFI call, conversions.

One assembly per buffer row: every buffer is ``[B, items]``. An agent's target rows (E, then
I) are padded to tiles of V rows (the kernel's vector width, one row per SIMD lane). Per
agent, per tile and per synapse set (afferent, E, I columns), a dense block ``[n_src][V]``
holds in lane l's slot k row l's k-th live synapse (C != 0) of the set, live ones first in
ascending column order: its folded constant C, its presynaptic index (``cols``) and its
weight W. ``counts`` holds, per tile and set, the largest live count of the tile's rows: the
kernel reads only those slots. Those slots are *packed* first, tile by tile and set by set,
the others after them (``slots`` maps each dense slot to its packed place), so the kernel
streams through what it reads with no gaps. ``consts`` then holds per agent 9 values per
synapse set (eta, five rule coefficients, three selectors) and alpha, beta, theta of E and I;
``acts`` holds a_E then a_I per agent, each padded to whole tiles. The packing is computed
once per lifetime, inside the jitted rollout, within each agent's region of the buffers, by
the kernel library's packer (``pack.cc``); :func:`native_params_reference` writes the same
packing in XLA's array operations, the packer's test oracle.

Row order: the tiles take an agent's E rows, and its I rows, sorted by their live synapse
counts (descending, stable, per assembly): rows with similar counts share a tile, so a tile's
count pads fewer short rows (the kernel read 59% useful lanes in row order, 67% sorted, on
the stage-2 model). ``rows`` maps each tile position to the row it holds; ``acts`` stay in
row order (the kernel reads and writes a tile's activations through ``rows``), so nothing
outside the kernel sees the order, and a row's drive sums the same terms in the same order:
the same numbers bit for bit.

Group path: where a group of V consecutive assemblies (a full group) shares an agent's rule
forms and the union of its lanes' live synapses needs fewer vector slots than their tiles,
the group's regions of that agent hold instead, lane-minor across the V regions, one vector
slot per (row, column) pair of the union, row by row (``modes`` flags it; ``counts`` holds
the group's per-row counts). An evolution's batches are made of such groups: frozen species,
and sorted coverage rows that differ from the best assembly in one species. Same numbers
bit for bit as the tile path (tested); ``slots`` indexes the flattened buffers, so packing
and unpacking work for both. The same model as ``hcce.neural.network``: a
test proves the two agree with each other and with the reference.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural.native.build import PACK_SUFFIX, Build, hardware_gather, load, vector_width
from hcce.neural.network import NetworkState, init_state, motor_from_motor_agent
from hcce.neural.params import NetworkParams, params_rows, repeat_rows
from hcce.neural.spec import NetworkSpec


@dataclass(frozen=True)
class TileLayout:
    """Static description of the tile buffers (hashable: part of the pytree structure)."""

    batch: int
    vector: int  # rows per tile: the kernel's SIMD width
    agent_meta: tuple[int, ...]  # per agent: n_e, n_i, n_a, c_off, w_off, act_off, link0, n_links
    link_meta: tuple[int, ...]  # per afferent link: offset in the outputs vector, size
    n_const: int
    n_weights: int
    n_acts: int
    n_tiles: int


def _tiles(n: int, vector: int) -> int:
    return -(-n // vector)


def tile_layout(spec: NetworkSpec, batch: int, vector: int) -> TileLayout:
    out_offset, start = {}, 0
    for agent in spec.agents:
        out_offset[agent.name], start = start, start + agent.n_e
    for sensor in spec.sensors:
        out_offset[sensor.name], start = start, start + sensor.size
    agent_meta, link_meta = [], []
    w_off = act_off = tiles = 0
    dense = sum(
        (_tiles(a.n_e, vector) + _tiles(a.n_i, vector))
        * vector
        * (sum(spec.source_size(lk.source) for lk in spec.links_onto(a.name)) + a.n_e + a.n_i)
        for a in spec.agents
    )
    c_off = dense  # the rule and population parameters follow the slots
    for agent in spec.agents:
        links = spec.links_onto(agent.name)
        n_a = sum(spec.source_size(lk.source) for lk in links)
        n_tiles = _tiles(agent.n_e, vector) + _tiles(agent.n_i, vector)
        n_pre = n_a + agent.n_e + agent.n_i
        if n_pre > np.iinfo(np.int16).max:
            raise ValueError(f"agent {agent.name!r}: {n_pre} presynaptic inputs (at most 32767)")
        if n_tiles * vector > np.iinfo(np.int16).max:
            n = agent.n_e + agent.n_i
            raise ValueError(f"agent {agent.name!r}: {n} neurons (tiles hold at most 32767 rows)")
        agent_meta += [agent.n_e, agent.n_i, n_a, c_off, w_off, act_off, len(link_meta) // 2]
        agent_meta.append(len(links))
        for lk in links:
            link_meta += [out_offset[lk.source], spec.source_size(lk.source)]
        c_off += 6 * 9 + 2 * 3
        w_off += n_tiles * vector * n_pre
        act_off += n_tiles * vector
        tiles += n_tiles
    return TileLayout(
        batch, vector, tuple(agent_meta), tuple(link_meta), c_off, w_off, act_off, tiles
    )


@dataclass(frozen=True)
class NativeParams:
    consts: jax.Array  # [B, n_const] float32: packed slots of C, then rule/population params
    cols: jax.Array  # [B, n_weights] int16: the presynaptic index of every packed slot
    counts: jax.Array  # [B, 3 * n_tiles] int32: slots to read per tile and set (group path:
    #                    the group's per-row counts)
    modes: jax.Array  # [B, n_agents] int32: 1 where the assembly's group takes the group path
    slots: jax.Array  # [B, n_weights] int32: where each dense tile slot is in the packed
    #                   buffers, as an index into all of them flattened ([B * n_weights])
    rows: jax.Array  # [B, n_acts] int16: per tile position, the agent's row (index into its
    #                  acts) that the tile path computes there
    layout: TileLayout
    spec: NetworkSpec


@dataclass(frozen=True)
class NativeState:
    weights: jax.Array  # [B, n_weights], in the blocks of NativeParams.cols
    acts: jax.Array  # [B, n_acts]


jax.tree_util.register_dataclass(
    NativeParams, ["consts", "cols", "counts", "modes", "slots", "rows"], ["layout", "spec"]
)
jax.tree_util.register_dataclass(NativeState, ["weights", "acts"], [])


def _agent_meta(layout: TileLayout, index: int) -> tuple[int, ...]:
    return layout.agent_meta[8 * index : 8 * index + 8]


def _padded_rows(blocks, n_e: int, n_i: int, vector: int) -> jax.Array:
    """Six set blocks ``[B, n_P, n_src]`` -> the agent's rows ``[B, rows, n_pre]``, E and I
    targets each padded with zero rows to whole tiles."""
    top = jnp.concatenate(blocks[:3], axis=-1)
    bottom = jnp.concatenate(blocks[3:], axis=-1)
    pad = lambda x, n: jnp.pad(x, ((0, 0), (0, _tiles(n, vector) * vector - n), (0, 0)))  # noqa: E731
    return jnp.concatenate([pad(top, n_e), pad(bottom, n_i)], axis=-2)


def _set_cuts(n_a: int, n_e: int, n_i: int) -> tuple[tuple[int, int], ...]:
    cuts = (0, n_a, n_a + n_e, n_a + n_e + n_i)
    return tuple(itertools.pairwise(cuts))


def _to_tiles(rows: jax.Array, vector: int) -> jax.Array:
    """``[B, rows, n]`` -> ``[B, tiles * n * vector]`` (slot-major, lane-minor per tile)."""
    b, r, n = rows.shape
    return rows.reshape(b, r // vector, vector, n).transpose(0, 1, 3, 2).reshape(b, -1)


def _from_tiles(flat: jax.Array, rows: int, n: int, vector: int) -> jax.Array:
    b = flat.shape[0]
    return flat.reshape(b, rows // vector, n, vector).transpose(0, 1, 3, 2).reshape(b, rows, n)


def _inverse(perm: jax.Array) -> jax.Array:
    """The inverse of permutations along the last axis, by one scatter (O(n), no sort)."""
    index = jnp.broadcast_to(jnp.arange(perm.shape[-1], dtype=jnp.int32), perm.shape)
    return jnp.put_along_axis(jnp.zeros_like(index), perm, index, axis=-1, inplace=False)


def _stable_partition(keep: jax.Array) -> jax.Array:
    """Where each element goes when the ``keep`` ones move first, both groups in order."""
    kept = jnp.cumsum(keep, axis=-1) - 1
    rest = keep.sum(-1, keepdims=True) + jnp.cumsum(~keep, axis=-1) - 1
    return jnp.where(keep, kept, rest).astype(jnp.int32)


def _orders(rows: jax.Array, cuts) -> list[jax.Array]:
    """Per set, each row's permutation putting its live columns first, ascending: a stable
    partition by cumulative sums (a stable argsort did the same and was ~14% of a two-trial
    rollout on XLA:CPU)."""
    return [_inverse(_stable_partition(rows[..., a:b] != 0)) for a, b in cuts]


def _permute(rows: jax.Array, orders, cuts) -> jax.Array:
    return jnp.concatenate(
        [
            jnp.take_along_axis(rows[..., a:b], o, axis=-1)
            for o, (a, b) in zip(orders, cuts, strict=True)
        ],
        axis=-1,
    )


def _take_rows(x: jax.Array, rows: jax.Array) -> jax.Array:
    """``x [B, R, ...]`` with its rows in the order ``rows [B, R]``."""
    index = rows.reshape(rows.shape + (1,) * (x.ndim - 2))
    return jnp.take_along_axis(x, index, axis=1)


def _row_order(live: jax.Array, n_e: int, vector: int) -> jax.Array:
    """``[B, R]``: the E rows, then the I rows, each by live count descending (stable)."""
    rows_e = _tiles(n_e, vector) * vector
    total = live.sum(-1)
    order_e = jnp.argsort(-total[:, :rows_e], axis=-1, stable=True)
    order_i = jnp.argsort(-total[:, rows_e:], axis=-1, stable=True) + rows_e
    return jnp.concatenate([order_e, order_i], axis=-1).astype(jnp.int32)


def _agent_orders(nparams: NativeParams):
    """Per agent: its spec, meta, per-set column permutations of the rows in tile order (from
    ``cols``) and the tile order of its rows."""
    layout = nparams.layout
    dense_cols = unpack(nparams, nparams.cols).astype(jnp.int32)
    for index, agent in enumerate(nparams.spec.agents):
        meta = _agent_meta(layout, index)
        n_e, n_i, n_a, _, w_off = meta[:5]
        n_pre = n_a + n_e + n_i
        n_rows = (_tiles(n_e, layout.vector) + _tiles(n_i, layout.vector)) * layout.vector
        block = dense_cols[:, w_off : w_off + n_rows * n_pre]
        cols = _from_tiles(block, n_rows, n_pre, layout.vector)
        cuts = _set_cuts(n_a, n_e, n_i)
        act_off = meta[5]
        rows = nparams.rows[:, act_off : act_off + n_rows].astype(jnp.int32)
        yield agent, meta, [cols[..., a:b] - a for a, b in cuts], cuts, rows


# A group of V assemblies takes the group path for an agent when its union of live synapses
# needs fewer vector slots than the tile path's, weighted by what a group slot costs against a
# tile slot. Measured the same when the group path came (~33 cycles each with their per-row and
# per-tile work, docs/performance.md, 2026-12-14, 84e54ef); since then a group slot got cheaper
# (one vector load of presynaptic values where a tile slot gathers eight, and a closed loop's
# plasticity fused into the next step's drive walk), so 0.6: on real stage-2 epochs under the
# native env step 1.04-1.15x a fresh run's epoch 3 and 1.13x an epoch 20 against 1, nothing
# late, where every group already takes it (docs/performance.md, 2026-12-25). Either path
# gives the same numbers, so the weight changes speed only.
GROUP_SLOT_COST = 0.6


def _rule_kinds(rule_sel: jax.Array) -> jax.Array:
    """``[B, 6]`` the kernel's update per set: 2 covariance tanh, 1 soft-bounded, 0 plain."""
    return jnp.where(
        rule_sel[..., 0] != 0, 2, jnp.where((rule_sel[..., 1] != 0) | (rule_sel[..., 2] != 0), 1, 0)
    )


def _batch_layout(params: NetworkParams, vector: int | None) -> tuple[int, int, TileLayout]:
    """``(batch, vector, layout)`` of ``params`` packed in tiles of ``vector`` rows (default:
    the kernel's width), the width checked."""
    batch = params_rows(params)
    v = vector or vector_width()
    if v not in (4, 8, 16):
        raise ValueError(f"vector width {v}: the kernel has tiles of 4, 8 or 16 rows")
    return batch, v, tile_layout(params.spec, batch, v)


def _rule_params(p, batch: int) -> list[jax.Array]:
    """One agent's rule parameters per set (eta, five coefficients, three selectors) and its
    populations' alpha, beta, theta, each ``[B, n]`` float32: the tail of ``consts``."""
    sets = jnp.concatenate([p.eta[..., None], p.rule_coef, p.rule_sel], axis=-1)
    pops = jnp.stack([p.alpha, p.beta, p.theta], axis=-1)
    return [
        sets.reshape(batch, -1).astype(jnp.float32),
        pops.reshape(batch, -1).astype(jnp.float32),
    ]


def native_params(
    params: NetworkParams, vector: int | None = None, groups: bool = True, sort_rows: bool = True
) -> NativeParams:
    """The tile layout of ``params``: ``vector`` rows per tile (4, 8 or 16), by default the
    loaded kernel's native SIMD width (the fast one). ``groups``: let groups of ``vector``
    consecutive assemblies that share an agent's connectivity take the kernel's group path
    for it; ``sort_rows``: tile the rows by live count (both the same results: the same terms
    summed in the same order; off only to test and measure that).

    Packed by the kernel library's packer (``pack.cc``, one call per agent), which gives the
    arrays of :func:`native_params_reference` (tested), the XLA formulation, bit for bit: on
    a real stage-2 call XLA's gathers and scatters took ~10% of each device's time."""
    spec = params.spec
    batch, v, layout = _batch_layout(params, vector)
    target = load() + PACK_SUFFIX
    full = batch // v * v if groups else 0  # assemblies in whole groups
    consts, cols, slots, counts, modes, row_maps, rules = [], [], [], [], [], [], []
    for index, agent in enumerate(spec.agents):
        meta = _agent_meta(layout, index)
        n_a, w_off = meta[2], meta[4]
        p = params.agents[agent.name]
        n_pre = n_a + agent.n_e + agent.n_i
        n_rows = (_tiles(agent.n_e, v) + _tiles(agent.n_i, v)) * v
        region = jax.ShapeDtypeStruct((batch, n_rows * n_pre), jnp.float32)
        shapes = (
            region,
            jax.ShapeDtypeStruct(region.shape, jnp.int16),
            jax.ShapeDtypeStruct(region.shape, jnp.int32),
            jax.ShapeDtypeStruct((batch, 3 * n_rows // v), jnp.int32),
            jax.ShapeDtypeStruct((batch,), jnp.int32),
            jax.ShapeDtypeStruct((batch, n_rows), jnp.int16),
        )
        out = jax.ffi.ffi_call(target, shapes)(
            *(c.astype(jnp.float32) for c in p.coef),
            _rule_kinds(p.rule_sel).astype(jnp.int32),
            vector=np.int64(v),
            sort_rows=np.int64(sort_rows),
            full=np.int64(full),
            w_off=np.int64(w_off),
            n_weights=np.int64(layout.n_weights),
            cost=np.float32(GROUP_SLOT_COST),
        )
        for into, x in zip((consts, cols, slots, counts, modes, row_maps), out, strict=True):
            into.append(x)
        rules += _rule_params(p, batch)
    return NativeParams(
        consts=jnp.concatenate([*consts, *rules], axis=-1),
        cols=jnp.concatenate(cols, axis=-1),
        counts=jnp.concatenate(counts, axis=-1),
        modes=jnp.stack(modes, axis=-1),
        slots=jnp.concatenate(slots, axis=-1),
        rows=jnp.concatenate(row_maps, axis=-1),
        layout=layout,
        spec=spec,
    )


def native_params_reference(
    params: NetworkParams, vector: int | None = None, groups: bool = True, sort_rows: bool = True
) -> NativeParams:
    """:func:`native_params` in XLA's array operations, the packing's reference: what each
    array holds, written as cumulative sums, sorts, gathers and scatters over the batch."""
    spec = params.spec
    batch, v, layout = _batch_layout(params, vector)
    full = batch // v * v if groups else 0  # assemblies in whole groups
    consts, cols, counts, places, rules, modes, row_maps = [], [], [], [], [], [], []
    for index, agent in enumerate(spec.agents):
        w_off = _agent_meta(layout, index)[4]
        p = params.agents[agent.name]
        rows = _padded_rows(p.coef, agent.n_e, agent.n_i, v).astype(jnp.float32)
        n_pre = rows.shape[-1]
        cuts = _set_cuts(n_pre - agent.n_e - agent.n_i, agent.n_e, agent.n_i)
        orders = _orders(rows, cuts)
        live = jnp.stack([(rows[..., a:b] != 0).sum(-1) for a, b in cuts], axis=-1)
        index = jnp.concatenate([o + a for o, (a, _) in zip(orders, cuts, strict=True)], -1)
        identity = jnp.broadcast_to(jnp.arange(rows.shape[1], dtype=jnp.int32), live.shape[:2])
        order = _row_order(live, agent.n_e, v) if sort_rows else identity
        tile_max = _take_rows(live, order).reshape(batch, -1, v, 3).max(axis=2)  # [B, tiles, 3]
        mode = jnp.zeros(batch, bool)
        if full:
            # The group path reads the rows in row order: its layout from them as they are,
            # weighed against the sorted tiles' count.
            owner, offset, g_count, cheaper = _group_layout(
                rows[:full] != 0, _to_tiles(index[:full], v), tile_max[:full], cuts, v
            )
            # One update form per set for the whole group: the tile path's arithmetic exactly.
            kinds = _rule_kinds(p.rule_sel[:full]).reshape(-1, v, 6)
            use = jnp.repeat((kinds == kinds[:, :1]).all(axis=(1, 2)) & cheaper, v)
            order = order.at[:full].set(jnp.where(use[:, None], identity[:full], order[:full]))
            mode = mode.at[:full].set(use)
        rows, index = _take_rows(rows, order), _take_rows(index, order)
        orders = [_take_rows(o, order) for o in orders]
        # tile_max stays the sorted tiles' count: it places and counts only the tile path's
        # assemblies (the group path's get theirs from _group_layout below).
        row_maps.append(order.astype(jnp.int16))
        consts.append(_to_tiles(_permute(rows, orders, cuts), v))
        rules += _rule_params(p, batch)
        tile_cols = _to_tiles(index, v)
        cols.append(tile_cols)
        # Tile path: per assembly, the slots the kernel reads first (tile, set, slot, lane
        # order) within the agent's region, so it streams through them with no gaps.
        local = _stable_partition(_to_tiles(_read_slots(tile_max, cuts, v), v))
        place = jnp.arange(batch, dtype=jnp.int32)[:, None] * layout.n_weights + w_off + local
        count = tile_max.reshape(batch, -1).astype(jnp.int32)
        if full:
            g_place = owner * layout.n_weights + w_off + offset
            place = place.at[:full].set(jnp.where(use[:, None], g_place, place[:full]))
            count = count.at[:full].set(jnp.where(use[:, None], g_count, count[:full]))
        places.append(place)
        counts.append(count)
        modes.append(mode)
    slots = jnp.concatenate(places, axis=-1)
    pack = lambda x: _pack(slots, jnp.concatenate(x, axis=-1))  # noqa: E731
    return NativeParams(
        consts=jnp.concatenate([pack(consts), *rules], axis=-1),
        cols=pack(cols).astype(jnp.int16),
        counts=jnp.concatenate(counts, axis=-1),
        modes=jnp.stack(modes, axis=-1).astype(jnp.int32),
        slots=slots,
        rows=jnp.concatenate(row_maps, axis=-1),
        layout=layout,
        spec=spec,
    )


def native_params_repeated(
    params: NetworkParams, reps: int, vector: int | None = None, groups: bool = True
) -> NativeParams:
    """:func:`native_params` of ``params`` repeated ``reps`` times along the batch axis, each
    row packed once instead of ``reps`` times: the same arrays (tested). A row's buffers depend
    on its own parameters and its group's; with K a whole number of groups the repeats' groups
    are the first K rows' groups, and only ``slots`` (indices into the whole batch) and the
    layout's batch size change. Otherwise the repeated rows are packed as they are."""
    k = params_rows(params)
    v = vector or vector_width()
    if reps == 1 or k % v:
        return native_params(repeat_rows(params, reps), v, groups)
    tiled = repeat_rows(native_params(params, v, groups), reps)
    first = jnp.arange(reps, dtype=jnp.int32).repeat(k)[:, None] * (k * tiled.layout.n_weights)
    return replace(tiled, slots=tiled.slots + first, layout=tile_layout(params.spec, k * reps, v))


def split_native_params(nparams: NativeParams, n: int) -> NativeParams | None:
    """``nparams`` of B rows as ``n`` consecutive batches of B / n (a leading axis of ``n``
    on every array), each the packing of its rows alone: ``slots`` counted from its first row,
    the layout's batch B / n. None where B / n is not a whole number of the kernel's groups
    (a batch would cut one)."""
    batch, v = nparams.layout.batch, nparams.layout.vector
    size = batch // n
    if batch % n or size % v:
        return None
    pieces = jax.tree.map(lambda x: x.reshape(n, size, *x.shape[1:]), nparams)
    first = jnp.arange(n, dtype=jnp.int32)[:, None, None] * (size * nparams.layout.n_weights)
    return replace(pieces, slots=pieces.slots - first, layout=tile_layout(nparams.spec, size, v))


def _group_layout(live: jax.Array, tile_cols: jax.Array, tile_max: jax.Array, cuts, v: int):
    """The group path's layout of one agent for ``full`` assemblies in groups of ``v``.

    ``live [full, rows, n_pre]``; ``tile_cols [full, rows * n_pre]`` the column of each dense
    tile slot; ``tile_max [full, tiles, 3]``. A group's row reads the union of its lanes'
    live synapses, row by row, sets in order, columns ascending (the group's vector slot u);
    the pairs no lane has follow. Lane l of slot u is float ``u * v + l`` of the group's
    regions of this agent taken one after the other (lane 0's first). Returns, per assembly
    and dense tile slot, the assembly and offset in its region where that slot goes
    ``[full, rows * n_pre]`` each; per assembly its region's counts (the group's per-row,
    per-set counts, ``[full, 3 * tiles]``); per group whether its path reads fewer slots."""
    full, n_rows, n_pre = live.shape
    g = full // v
    union = live.reshape(g, v, n_rows, n_pre).any(axis=1)  # [G, rows, n_pre]
    rank = _stable_partition(union.reshape(g, -1))  # vector slot of each (row, column) pair
    rows_of = np.broadcast_to(np.arange(n_rows, dtype=np.int32)[None, :, None], (1, n_rows, n_pre))
    pair = jnp.asarray(_to_tiles(rows_of, v)) * n_pre + tile_cols  # [full, rows * n_pre]
    flat = jnp.take_along_axis(jnp.repeat(rank, v, axis=0), pair, axis=-1) * v
    flat = flat + jnp.arange(full, dtype=jnp.int32)[:, None] % v
    region = n_rows * n_pre
    first = (jnp.arange(full, dtype=jnp.int32) // v * v)[:, None]  # the group's lane 0
    per_row = jnp.stack([union[..., a:b].sum(-1) for a, b in cuts], axis=-1)  # [G, rows, 3]
    cheaper = union.sum((1, 2)) * GROUP_SLOT_COST < tile_max.reshape(g, -1).sum(-1)
    return (
        first + flat // region,
        flat % region,
        per_row.reshape(full, -1).astype(jnp.int32),
        cheaper,
    )


def _read_slots(tile_max: jax.Array, cuts, vector: int) -> jax.Array:
    """``[B, rows, n_pre]``: True where a slot's rank within its row's set is below its tile's
    count (``tile_max [B, tiles, 3]``), i.e. where the kernel reads."""
    per_row = jnp.repeat(tile_max, vector, axis=1)  # [B, rows, 3]
    parts = [jnp.arange(b - a) < per_row[..., s, None] for s, (a, b) in enumerate(cuts)]
    return jnp.concatenate(parts, axis=-1)


def _pack(slots: jax.Array, dense: jax.Array) -> jax.Array:
    flat = jnp.zeros(dense.size, dense.dtype).at[slots.reshape(-1)]
    return flat.set(dense.reshape(-1), unique_indices=True).reshape(dense.shape)


def unpack(nparams: NativeParams, packed: jax.Array) -> jax.Array:
    """Packed slots ``[B, n_weights]`` (weights, cols) back in the dense tile order."""
    return packed.reshape(-1)[nparams.slots]


def _padded_acts(acts: jax.Array, n: int, vector: int) -> jax.Array:
    return jnp.pad(acts, ((0, 0), (0, _tiles(n, vector) * vector - n)))


def to_native_state(nparams: NativeParams, state: NetworkState) -> NativeState:
    v = nparams.layout.vector
    weights, acts = [], []
    for agent, _, orders, cuts, order in _agent_orders(nparams):
        rows = _take_rows(_padded_rows(state.weights[agent.name], agent.n_e, agent.n_i, v), order)
        weights.append(_to_tiles(_permute(rows, orders, cuts), v))
        a_e, a_i = state.activations[agent.name]
        acts += [_padded_acts(a_e, agent.n_e, v), _padded_acts(a_i, agent.n_i, v)]
    return NativeState(
        weights=_pack(nparams.slots, jnp.concatenate(weights, axis=-1).astype(jnp.float32)),
        acts=jnp.concatenate(acts, axis=-1).astype(jnp.float32),
    )


def native_init(nparams: NativeParams, params: NetworkParams) -> NativeState:
    """Fresh lifetime (activations 0, weights at w0) in the tile layout."""
    return to_native_state(nparams, init_state(params))


def to_network_state(nparams: NativeParams, nstate: NativeState) -> NetworkState:
    """The tile state back in the pure-JAX path's layout (for tests, measures, inspection)."""
    v = nparams.layout.vector
    activations, blocks = {}, {}
    dense_weights = unpack(nparams, nstate.weights)
    for agent, meta, orders, cuts, order in _agent_orders(nparams):
        n_e, n_i, n_a, _, w_off, act_off = meta[:6]
        n_pre = n_a + n_e + n_i
        rows_e, rows_i = _tiles(n_e, v) * v, _tiles(n_i, v) * v
        activations[agent.name] = (
            nstate.acts[:, act_off : act_off + n_e],
            nstate.acts[:, act_off + rows_e : act_off + rows_e + n_i],
        )
        flat = dense_weights[:, w_off : w_off + (rows_e + rows_i) * n_pre]
        permuted = _from_tiles(flat, rows_e + rows_i, n_pre, v)
        inverse = [_inverse(o) for o in orders]
        rows = _take_rows(_permute(permuted, inverse, cuts), _inverse(order))
        blocks[agent.name] = tuple(
            rows[:, r0:r1, a:b] for r0, r1 in ((0, n_e), (rows_e, rows_e + n_i)) for a, b in cuts
        )
    return NetworkState(activations=activations, weights=blocks)


def available_cores() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def default_threads() -> int:
    """Kernel threads: ``HCCE_THREADS``, else one per available core."""
    env = os.environ.get("HCCE_THREADS")
    if env:
        return max(1, int(env))
    return available_cores()


def native_step(
    nparams: NativeParams,
    nstate: NativeState,
    sensors: jax.Array,
    lesion: jax.Array | None = None,
    *,
    learn: bool = True,
    threads: int | None = None,
    build: Build | None = None,
    gather: bool | None = None,
) -> NativeState:
    """One synchronous step of all B assemblies through the C++ kernel, the same model as
    :func:`hcce.neural.network.step`. ``sensors [B, n_sensor_inputs]``, ``lesion [B, n_agents]``;
    ``build``: which kernel build (default: the widest this CPU runs, ``HCCE_ISA``);
    ``gather``: the tile path by the gather instruction (None: this host's choice,
    :func:`~hcce.neural.native.build.hardware_gather`; the same numbers either way).
    """
    target = load(build)
    layout = nparams.layout
    n_agents = len(nparams.spec.agents)
    if lesion is None:
        lesion = jnp.zeros((layout.batch, n_agents), jnp.float32)
    call = jax.ffi.ffi_call(
        target,
        (
            jax.ShapeDtypeStruct(nstate.weights.shape, jnp.float32),
            jax.ShapeDtypeStruct(nstate.acts.shape, jnp.float32),
        ),
        input_output_aliases={5: 0, 6: 1},
    )
    weights, acts = call(
        *kernel_buffers(nparams, nstate),
        sensors.astype(jnp.float32),
        lesion.astype(jnp.float32),
        **kernel_attributes(layout, learn, threads or default_threads(), gather),
    )
    return NativeState(weights=weights, acts=acts)


def kernel_buffers(nparams: NativeParams, nstate: NativeState) -> tuple[jax.Array, ...]:
    """The first seven operands of every kernel call (the brain step, the closed loop): the
    layout's buffers, then the state (operands 5 and 6, which the call updates in place)."""
    p = nparams
    return (p.consts, p.cols, p.counts, p.modes, p.rows, nstate.weights, nstate.acts)


def kernel_attributes(
    layout: TileLayout, learn: bool, threads: int, gather: bool | None = None
) -> dict:
    """The brain's attributes of every kernel call (``gather`` None: this host's choice)."""
    gather = hardware_gather() if gather is None else gather
    return dict(
        agent_meta=np.asarray(layout.agent_meta, np.int64),
        link_meta=np.asarray(layout.link_meta, np.int64),
        learn=np.int64(learn),
        threads=np.int64(threads),
        vector=np.int64(layout.vector),
        gather=np.int64(gather),  # speed only: the same values either way
    )


def native_outputs(nparams: NativeParams, nstate: NativeState, agent: str) -> jax.Array:
    """Excitatory activations ``[B, n_E]`` of one agent (no lesion applied)."""
    names = [a.name for a in nparams.spec.agents]
    n_e, _, _, _, _, act_off, _, _ = _agent_meta(nparams.layout, names.index(agent))
    return nstate.acts[:, act_off : act_off + n_e]


def native_outputs_many(
    nparams: NativeParams, nstate: NativeState, agents: tuple[str, ...]
) -> dict[str, jax.Array]:
    """:func:`native_outputs` of several agents."""
    return {agent: native_outputs(nparams, nstate, agent) for agent in agents}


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
    build: Build | None = None,
):
    """``lax.scan`` of :func:`native_step` over ``sensor_seq [T, B, n]``; returns the final
    state and the motor commands ``[T, B, 2]``, as :func:`hcce.neural.network.simulate`."""
    has_motor = nparams.spec.motor is not None

    def body(st, sensors):
        st = native_step(nparams, st, sensors, lesion, learn=learn, threads=threads, build=build)
        out = native_motor(nparams, st, lesion) if has_motor else jnp.zeros(0)
        return st, out

    return jax.lax.scan(body, nstate, sensor_seq)
