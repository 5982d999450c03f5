"""Decoding of cortical and link genomes against hand-computed values (docs/model.md §3.3–§3.4),
and the clear errors for bad genomes and bad network descriptions."""

from __future__ import annotations

import re

import numpy as np
import pytest
from neural_cases import SMALL, one, random_genomes

from hcce.neural import reference
from hcce.neural.config import NeuralConfig
from hcce.neural.genome import GenomeError, decode_cortical, decode_link, decode_rule
from hcce.neural.params import build_params, decode_network
from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec, NetworkSpecError


def test_known_cortical_genome_decodes_by_hand() -> None:
    g = np.zeros(36)
    g[0:6] = [0.0, 0.5, 1.0, 0.25, 0.75, 0.1]
    g[6:30] = np.tile([0.35, 1.0, 0.5, 0.2], 6)
    g[6] = 0.0  # set 0: rule 0, the rest as above
    g[30:36] = [0.0, 1.0, 0.5, 1.0, 0.0, 0.25]
    d = decode_cortical(g)
    np.testing.assert_allclose(d.radius, [0.0, 0.3, 0.6, 0.15, 0.45, 0.06])
    assert d.rule.tolist() == [0, 3, 3, 3, 3, 3]
    np.testing.assert_allclose(d.eta, 0.3)  # gene 1 -> eta_max
    np.testing.assert_allclose(d.gain, 2.0)
    np.testing.assert_allclose(d.w0, 0.2)
    np.testing.assert_allclose(d.alpha, [0.05, 1.0])
    np.testing.assert_allclose(d.beta, [10.0, 1.0])
    np.testing.assert_allclose(d.theta, [0.5, 0.25])


@pytest.mark.parametrize("k", range(10))
def test_rule_bins_start_at_tenths(k: int) -> None:
    assert decode_rule(np.array(k / 10)) == k
    assert decode_rule(np.array((k + 1) / 10 - 1e-12)) == k
    assert decode_rule(np.array(1.0)) == 9


def test_learning_rate_is_log_uniform() -> None:
    g = np.zeros(36)
    g[7::4][:6] = [0.0, 1 / 3, 2 / 3, 1.0, 0.5, 0.0]
    eta = decode_cortical(g).eta
    np.testing.assert_allclose(eta[:4], [3e-4, 3e-3, 3e-2, 0.3], rtol=1e-12)
    np.testing.assert_allclose(eta[4], 0.3 * 10**-1.5, rtol=1e-12)


def test_link_terminals_and_activity() -> None:
    # Default range: gene g -> -0.25 + 1.5 g, interleaved (x, y) per source neuron.
    genes = np.array([0.0, 0.5, 0.5, 0.5, 1.0, 0.5, 1 / 6, 5 / 6])
    terms, active = decode_link(genes, 4)
    np.testing.assert_allclose(terms, [[-0.25, 0.5], [0.5, 0.5], [1.25, 0.5], [0.0, 1.0]])
    assert active.tolist() == [False, True, False, True]
    # x = 1.3 lies beyond the default range; a wider range reaches it, and it is inactive.
    wide = NeuralConfig(terminal_range=(-0.5, 1.5))
    terms, active = decode_link(np.array([0.9, 0.5]), 1, wide)
    np.testing.assert_allclose(terms[0, 0], 1.3)
    assert not active[0]


@pytest.mark.parametrize(
    ("genes", "message"),
    [
        (np.zeros(35), "expected 36 genes, got 35"),
        (np.full(36, 1.5), "outside [0, 1]"),
        (np.r_[np.zeros(35), np.nan], "gene (35,) = nan"),
        (np.r_[-1e-9, np.zeros(35)], "outside [0, 1]"),
        (np.full(36, 0.5 + 0j), "genes must be real numbers, got dtype complex128"),
        (np.array(["0.5"] * 36), "genes must be real numbers, got dtype <U3"),
    ],
)
def test_bad_cortical_genome(genes, message) -> None:
    with pytest.raises(GenomeError, match=r"genome 'PFC'.*" + re.escape(message)):
        decode_cortical(genes, name="PFC")


def test_bad_specs_name_the_item() -> None:
    with pytest.raises(NetworkSpecError, match="'PFC': E grid"):
        AgentSpec("PFC", (0, 3), (2, 2))
    with pytest.raises(NetworkSpecError, match="'PFC': I grid"):
        AgentSpec("PFC", (3, 3), (2, 1.5))
    a = AgentSpec("PFC", (3, 3), (2, 2))
    with pytest.raises(NetworkSpecError, match="'PPC->PFC': unknown source 'PPC'"):
        NetworkSpec(agents=(a,), links=(LinkSpec("PPC", "PFC"),))
    with pytest.raises(NetworkSpecError, match="'PFC->VTA': target 'VTA' is unknown"):
        NetworkSpec(agents=(a,), links=(LinkSpec("PFC", "VTA"),))
    with pytest.raises(NetworkSpecError, match="'PFC->light': target 'light' is a sensor"):
        NetworkSpec(agents=(a,), links=(LinkSpec("PFC", "light"),))
    with pytest.raises(NetworkSpecError, match="motor agent 'SC'"):
        NetworkSpec(agents=(a,), links=(), motor="SC")
    with pytest.raises(NetworkSpecError, match="'PFC' is used twice"):
        NetworkSpec(agents=(a, a), links=())


def test_build_params_names_bad_genomes(rng) -> None:
    spec = NetworkSpec(agents=(AgentSpec("A", (2, 2), (1, 1)),), links=(LinkSpec("light", "A"),))
    good = {"A": rng.random((3, 36)), "light->A": rng.random((3, 16))}
    build_params(spec, good)
    with pytest.raises(GenomeError, match="no genome for 'light->A'"):
        build_params(spec, {"A": good["A"]})
    with pytest.raises(GenomeError, match="'distance->A' names no agent or link"):
        build_params(spec, {**good, "distance->A": good["light->A"]})
    with pytest.raises(GenomeError, match="'light->A': expected 16 genes, got 15"):
        build_params(spec, {**good, "light->A": good["light->A"][:, :15]})
    with pytest.raises(GenomeError, match="disagree on the batch size"):
        build_params(spec, {**good, "A": good["A"][:2]})


@pytest.mark.parametrize("radius", [0.0, 0.37, 1.0])
def test_connectivity_masks_match_reference_synapses(radius) -> None:
    genomes = random_genomes(SMALL, 3, np.random.default_rng(9), radius=np.full(3, radius))
    decoded = decode_network(SMALL, genomes)
    for b in range(3):
        net = reference.build(SMALL, one(genomes, b))
        for ag in net.agents:
            offsets = np.cumsum([0] + [n for _, n in ag.afferent])
            for s, (src, _) in enumerate(reference.SETS):
                expected = np.zeros_like(decoded[ag.name].masks[s][b])
                for n, syns in enumerate(ag.synapses[s]):
                    for link, j in syns:
                        expected[n, (offsets[link] if src == "A" else 0) + j] = True
                np.testing.assert_array_equal(decoded[ag.name].masks[s][b], expected)
    total = sum(m.sum() for d in decoded.values() for m in d.masks)
    assert (total == 0) == (radius == 0.0)
    assert decoded["P"].genes.rule.dtype == np.int32
