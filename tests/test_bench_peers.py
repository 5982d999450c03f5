"""``hcce bench peers``: the flat network handed to Brian2 is the model (checked against the
NumPy reference, no Brian2 needed), and where Brian2 is installed both simulators compute the
same trajectory."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hcce.bench import peers
from hcce.bench.models import stage2_spec, tiny_spec
from hcce.cli import app
from hcce.neural import reference


@pytest.mark.parametrize("spec", [tiny_spec(), stage2_spec()], ids=["tiny", "stage2"])
def test_the_flat_network_steps_as_the_reference(spec) -> None:
    """Oracle: the reference's own step (per-link means, sources at t, learning with y at
    t + 1); the flat form sums c·w·x with c = sign·gain/count, as Brian2 is given it."""
    genomes = peers.one_rule_genomes(spec, seed=3)
    sensors = np.random.default_rng(4).random(spec.n_sensor_inputs)
    flat = peers.flatten(spec, genomes)
    assert flat.pre.size > 0 and np.all(flat.eta > 0)
    steps = 25
    rates = peers.flat_run(flat, sensors, steps)
    net = reference.build(spec, genomes)
    state = reference.init(net)
    for t in range(steps):
        state = reference.step(net, state, sensors)
        for name, (first, n_e, n_i) in flat.offsets.items():
            np.testing.assert_allclose(rates[t, first : first + n_e], state[name]["E"], atol=1e-12)
            i = slice(first + n_e, first + n_e + n_i)
            np.testing.assert_allclose(rates[t, i], state[name]["I"], atol=1e-12)
    assert np.ptp(rates[-1][~flat.sensor]) > 0  # the rates are not all alike


def test_every_set_learns_by_the_one_rule() -> None:
    net = reference.build(stage2_spec(), peers.one_rule_genomes(stage2_spec()))
    assert {st["rule"] for ag in net.agents for st in ag.genes["sets"]} == {peers.RULE}


def test_bench_peers_quick_same_trajectory() -> None:
    pytest.importorskip("brian2")
    result = CliRunner().invoke(app, ["bench", "peers", "--quick", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output.strip().splitlines()[-1])
    assert out["brian2"]["numpy"]["same"] is True
    assert out["hcce_native_b1"] > 0 and out["brian2"]["numpy"]["network_steps_per_s"] > 0
