"""Batched network parameters: genomes of B assemblies -> one pytree with a leading B axis.

docs/model.md §3.1, §3.6, §10. Every assembly of a model has the same shapes (grids are fixed, radii
only change masks), so a batch is one pytree. For each agent and each of the six synapse sets
the mask, gain, sign and the per-link mean are folded into one constant matrix

    C[n, j] = sign_s * g_s * mask[n, j] / count_{l(j)}(n)

(``count_l(n)``: synapses of target n from link l, or from the set's source for E and I sets;
0 where there are none), so the drive is ``h_n = sum_s sum_j C_s[n, j] w_nj x_j``: a mean per
link, summed over links. Decoding happens once, in float64 (``decode_network``: genes,
boolean masks, rule ids); ``build_params`` casts the folded constants to the run's dtype.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from hcce.neural.genome import (
    SYNAPSE_SETS,
    CorticalGenes,
    GenomeError,
    decode_cortical,
    decode_link,
)
from hcce.neural.geometry import grid_positions, neighbourhood_mask, pairwise_distances
from hcce.neural.rules import RULE_COEFFICIENTS, RULE_SELECTORS
from hcce.neural.spec import AgentSpec, NetworkSpec


@dataclass(frozen=True)
class AgentParams:
    """One agent's parameters for B assemblies; per-set tuples follow ``SYNAPSE_SETS``."""

    coef: tuple[jax.Array, ...]  # 6 x [B, n_target, n_source]: sign * gain * mask / count
    w0: jax.Array  # [B, 6] initial weight per set
    eta: jax.Array  # [B, 6]
    rule_coef: jax.Array  # [B, 6, 5] monomial coefficients of each set's rule
    rule_sel: jax.Array  # [B, 6, 3] soft-bounded term selector
    alpha: jax.Array  # [B, 2] (E, I)
    beta: jax.Array  # [B, 2]
    theta: jax.Array  # [B, 2]


@dataclass(frozen=True)
class NetworkParams:
    """All agents of a batch of assemblies; ``spec`` is static (part of the tree structure)."""

    agents: dict[str, AgentParams]
    spec: NetworkSpec


jax.tree_util.register_dataclass(
    AgentParams,
    data_fields=["coef", "w0", "eta", "rule_coef", "rule_sel", "alpha", "beta", "theta"],
    meta_fields=[],
)
jax.tree_util.register_dataclass(NetworkParams, data_fields=["agents"], meta_fields=["spec"])


def params_rows(params: NetworkParams) -> int:
    """How many assemblies (rows of the batch axis) ``params`` holds."""
    return next(iter(params.agents.values())).w0.shape[0]


def repeat_rows(tree, reps: int):
    """Every leaf of ``tree`` (arrays with a batch axis first) repeated ``reps`` times along
    it: row ``r·K + i`` is row ``i``."""
    if reps == 1:
        return tree
    return jax.tree.map(lambda x: jnp.tile(x, (reps,) + (1,) * (jnp.ndim(x) - 1)), tree)


def batch_size(genomes: Mapping[str, np.ndarray]) -> int:
    sizes = {name: np.shape(g)[0] if np.ndim(g) == 2 else None for name, g in genomes.items()}
    for name, size in sizes.items():
        if size is None:
            raise GenomeError(f"genome {name!r}: expected a [B, genes] array")
    if len(set(sizes.values())) > 1:
        raise GenomeError(f"genomes disagree on the batch size: {sizes}")
    return next(iter(sizes.values()))


def check_genome_names(spec: NetworkSpec, genomes: Mapping[str, np.ndarray]) -> None:
    expected = spec.genome_lengths()
    missing = [name for name in expected if name not in genomes]
    extra = [name for name in genomes if name not in expected]
    if missing:
        raise GenomeError(f"no genome for {missing[0]!r} (the network needs {list(expected)})")
    if extra:
        raise GenomeError(f"genome {extra[0]!r} names no agent or link of the network")


def afferent_terminals(
    spec: NetworkSpec, agent: str, genomes: Mapping[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Terminals ``[B, n_A, 2]``, active flags ``[B, n_A]`` and link index ``[n_A]`` of the
    links onto ``agent``, concatenated in link order."""
    links = spec.links_onto(agent)
    b = batch_size(genomes)
    terms, active, owner = [np.zeros((b, 0, 2))], [np.zeros((b, 0), bool)], [np.zeros(0, int)]
    for index, link in enumerate(links):
        n = spec.source_size(link.source)
        t, a = decode_link(genomes[link.name], n, spec.config, name=link.name)
        terms.append(t)
        active.append(a)
        owner.append(np.full(n, index))
    return np.concatenate(terms, 1), np.concatenate(active, 1), np.concatenate(owner)


def per_link_mean(mask: np.ndarray, owner: np.ndarray, n_links: int) -> np.ndarray:
    """``mask / count_{l(j)}(n)``: the weight of each synapse in its link's mean (0 if none)."""
    out = np.zeros(mask.shape, dtype=np.float64)
    for link in range(n_links):
        cols = owner == link
        count = mask[..., cols].sum(axis=-1, keepdims=True)
        out[..., cols] = np.where(count > 0, mask[..., cols] / np.maximum(count, 1), 0.0)
    return out


def set_masks(
    agent: AgentSpec, radius: np.ndarray, terminals: np.ndarray, active: np.ndarray
) -> list[np.ndarray]:
    """Boolean masks ``[B, n_target, n_source]`` of the six synapse sets."""
    positions = {"E": grid_positions(agent.e_grid), "I": grid_positions(agent.i_grid)}
    masks = []
    for s, (src, tgt) in enumerate(SYNAPSE_SETS):
        if src == "A":
            dist = pairwise_distances(positions[tgt][None], terminals)
            masks.append(neighbourhood_mask(dist, radius[:, s], source_active=active))
        else:
            dist = pairwise_distances(positions[tgt], positions[src])[None]
            masks.append(neighbourhood_mask(dist, radius[:, s], exclude_self=src == tgt))
    return masks


@dataclass(frozen=True)
class DecodedAgent:
    """One agent of B assemblies decoded in float64 (host NumPy): its genes, the boolean
    connectivity mask of each set, and each synapse's share of its link (or set) mean."""

    genes: CorticalGenes
    masks: tuple[np.ndarray, ...]  # 6 x bool [B, n_target, n_source]
    shares: tuple[np.ndarray, ...]  # 6 x float64 [B, n_target, n_source]: mask / count


jax.tree_util.register_dataclass(
    DecodedAgent, data_fields=["genes", "masks", "shares"], meta_fields=[]
)


def decode_network(
    spec: NetworkSpec, genomes: Mapping[str, np.ndarray], only: Sequence[str] | None = None
) -> dict[str, DecodedAgent]:
    """Every agent's genome and the genomes of the links onto it, decoded (model.md §3.3–§3.4);
    ``only``: just the agents named (an agent's decoding reads nothing of the others)."""
    check_genome_names(spec, genomes)
    batch_size(genomes)
    decoded = {}
    for agent in spec.agents:
        if only is not None and agent.name not in only:
            continue
        genes = decode_cortical(genomes[agent.name], spec.config, name=agent.name)
        terminals, active, owner = afferent_terminals(spec, agent.name, genomes)
        n_links = len(spec.links_onto(agent.name))
        masks = set_masks(agent, genes.radius, terminals, active)
        shares = []
        for (src, _), mask in zip(SYNAPSE_SETS, masks, strict=True):
            if src == "A":
                shares.append(per_link_mean(mask, owner, n_links))
            else:
                count = mask.sum(axis=-1, keepdims=True)
                shares.append(np.where(count > 0, mask / np.maximum(count, 1), 0.0))
        decoded[agent.name] = DecodedAgent(genes, tuple(masks), tuple(shares))
    return decoded


def build_params(
    spec: NetworkSpec,
    genomes: Mapping[str, np.ndarray],
    dtype=jnp.float32,
    host: bool = False,
    only: Sequence[str] | None = None,
) -> NetworkParams:
    """Decode every agent's and link's genome ``[B, d]`` into one batched parameter pytree;
    ``host``: NumPy arrays instead of JAX ones (``dtype`` float64: the values before the cast
    to the run's dtype, a function of which the run's parameters are); ``only``: just these
    agents' parameters (not a network to run)."""
    asarray = np.asarray if host else jnp.asarray
    agents = {}
    for name, d in decode_network(spec, genomes, only).items():
        g = d.genes
        sign = np.array([-1.0 if src == "I" else 1.0 for src, _ in SYNAPSE_SETS])
        coef = tuple(
            asarray(sign[s] * g.gain[:, s, None, None] * share, dtype)
            for s, share in enumerate(d.shares)
        )
        agents[name] = AgentParams(
            coef=coef,
            w0=asarray(g.w0, dtype),
            eta=asarray(g.eta, dtype),
            rule_coef=asarray(RULE_COEFFICIENTS[g.rule], dtype),
            rule_sel=asarray(RULE_SELECTORS[g.rule], dtype),
            alpha=asarray(g.alpha, dtype),
            beta=asarray(g.beta, dtype),
            theta=asarray(g.theta, dtype),
        )
    return NetworkParams(agents=agents, spec=spec)
