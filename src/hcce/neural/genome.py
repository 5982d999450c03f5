"""Decoding of cortical and link agent genomes (docs/model.md §3.3, §3.4).

Cortical genome, 36 genes in [0, 1], in this order (set order ``SYNAPSE_SETS``):
  genes[0:6]    radius of each synapse set, ``r in [0, radius_max]``;
  genes[6:30]   per set, four genes: rule ``rho = min(9, floor(10 g))``, learning rate
                ``eta = eta_max * 10**(-eta_decades (1 - g))`` (log scale), gain ``[0, gain_max]``,
                initial weight ``w0 in [0, 1]``;
  genes[30:36]  per population (E, then I): alpha, beta, theta.
Link genome: one (x, y) per source neuron, interleaved ``x0, y0, x1, y1, ...``, each decoded to
``terminal_range``; a terminal outside ``[0, 1]^2`` is inactive.

Decoding is done once, in float64 NumPy, for any leading batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np

from hcce.errors import HcceError
from hcce.neural.config import NeuralConfig
from hcce.neural.spec import CORTICAL_GENOME_LENGTH

# (source, target) of the six synapse sets; source A = afferent terminals of links.
SYNAPSE_SETS = (("A", "E"), ("E", "E"), ("I", "E"), ("A", "I"), ("E", "I"), ("I", "I"))
SET_NAMES = tuple(f"{s}->{t}" for s, t in SYNAPSE_SETS)
N_RULES = 10


class GenomeError(HcceError):
    """A genome of the wrong type or length, or with values outside [0, 1]; names it."""


def check_genome(genes: np.ndarray, length: int, name: str) -> np.ndarray:
    """Return ``genes`` as float64 after checking its type, its last axis and its values."""
    raw = np.asarray(genes)
    if raw.dtype.kind not in "biuf":  # complex would lose its imaginary part with a warning
        raise GenomeError(f"genome {name!r}: genes must be real numbers, got dtype {raw.dtype}")
    arr = raw.astype(np.float64)
    if arr.ndim == 0 or arr.shape[-1] != length:
        got = arr.shape[-1] if arr.ndim else "a scalar"
        raise GenomeError(f"genome {name!r}: expected {length} genes, got {got}")
    bad = ~((arr >= 0.0) & (arr <= 1.0))  # NaN fails both comparisons
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise GenomeError(f"genome {name!r}: gene {index} = {arr[index]} is outside [0, 1]")
    return arr


def linear(genes: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return lo + (hi - lo) * genes


def decode_rule(genes: np.ndarray) -> np.ndarray:
    """``rho = min(9, floor(10 g))``: ten equal bins, gene 1.0 in the last."""
    return np.minimum(N_RULES - 1, np.floor(N_RULES * genes)).astype(np.int32)


def decode_eta(genes: np.ndarray, config: NeuralConfig) -> np.ndarray:
    return config.eta_max * 10.0 ** (-config.eta_decades * (1.0 - genes))


@dataclass(frozen=True)
class CorticalGenes:
    """Decoded cortical genome; per-set arrays ``[..., 6]``, per-population ``[..., 2]``."""

    radius: np.ndarray
    rule: np.ndarray
    eta: np.ndarray
    gain: np.ndarray
    w0: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    theta: np.ndarray


jax.tree_util.register_dataclass(
    CorticalGenes,
    data_fields=["radius", "rule", "eta", "gain", "w0", "alpha", "beta", "theta"],
    meta_fields=[],
)


def decode_cortical(
    genes: np.ndarray, config: NeuralConfig | None = None, name: str = "cortical"
) -> CorticalGenes:
    config = config or NeuralConfig()
    g = check_genome(genes, CORTICAL_GENOME_LENGTH, name)
    per_set = g[..., 6:30].reshape(*g.shape[:-1], 6, 4)
    per_pop = g[..., 30:36].reshape(*g.shape[:-1], 2, 3)
    return CorticalGenes(
        radius=linear(g[..., 0:6], 0.0, config.radius_max),
        rule=decode_rule(per_set[..., 0]),
        eta=decode_eta(per_set[..., 1], config),
        gain=linear(per_set[..., 2], 0.0, config.gain_max),
        w0=per_set[..., 3].copy(),
        alpha=linear(per_pop[..., 0], *config.alpha_range),
        beta=linear(per_pop[..., 1], *config.beta_range),
        theta=linear(per_pop[..., 2], *config.theta_range),
    )


def decode_link(
    genes: np.ndarray, n_source: int, config: NeuralConfig | None = None, name: str = "link"
) -> tuple[np.ndarray, np.ndarray]:
    """Terminals ``[..., n_source, 2]`` on the target plane and their ``active`` flags."""
    config = config or NeuralConfig()
    g = check_genome(genes, 2 * n_source, name)
    terminals = linear(g, *config.terminal_range).reshape(*g.shape[:-1], n_source, 2)
    active = np.all((terminals >= 0.0) & (terminals <= 1.0), axis=-1)
    return terminals, active
