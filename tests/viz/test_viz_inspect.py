"""``hcce inspect``: the decoded champion of a known genome, checked against docs/model.md §3.3–§3.4
computed by hand here, and the CLI naming every agent, link and species."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner
from viz_cases import STAGE_1

from hcce import store
from hcce.brain.model import model_to_dict
from hcce.cli import app
from hcce.experiments import replay as rp
from hcce.experiments.spec import experiment_from_text
from hcce.neural.rules import RULE_NAMES
from hcce.viz.inspect import inspect_tables

SETS = ("A->E", "E->E", "I->E", "A->I", "E->I", "I->I")
RADIUS = [0.0, 0.25, 0.5, 0.75, 1.0, 0.1]
RULE = [0.05, 0.15, 0.45, 0.75, 0.85, 1.0]
ETA = [0.0, 0.5, 1.0, 0.25, 0.75, 0.1]
GAIN = [0.0, 0.25, 0.5, 0.75, 1.0, 0.2]
W0 = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
POPS = {"E": (0.0, 0.5, 1.0), "I": (1.0, 0.0, 0.25)}  # alpha, beta, theta genes


def known_agent_genome() -> np.ndarray:
    per_set = np.stack([RULE, ETA, GAIN, W0], axis=-1).ravel()
    return np.concatenate([RADIUS, per_set, *POPS.values()])


@pytest.fixture
def champion_file(tmp_path: Path, rng: np.random.Generator) -> Path:
    exp = experiment_from_text(STAGE_1, "v1.toml")
    genomes = {n: rng.uniform(size=k) for n, k in exp.model.genome_lengths().items()}
    genomes["A"] = known_agent_genome()
    genomes["distance->A"] = np.full(16, 0.5)  # every terminal at the plane's centre
    genomes["light->A"] = np.zeros(16)  # every terminal at (-0.25, -0.25): off the plane
    genomes["A->SC"] = np.concatenate([np.full(8, 0.5), np.ones(10)])  # 4 of 9 on the plane
    return store.save_champion(
        tmp_path / "known.npz", genomes, model_to_dict(exp.model), seed=3, experiment="v1",
        meta={"experiment_text": STAGE_1}, ids={"top": 0},
    )  # fmt: skip


def _render(champion_file: Path) -> str:
    console = Console(width=200, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    for table in inspect_tables(rp.load(str(champion_file))):
        console.print(table)
    console.file.close()
    return console.export_text()


def test_inspect_matches_the_design_decoding(champion_file: Path) -> None:
    text = _render(champion_file)
    block = text.split("agent A (E 3x3, I 1x1)")[1].split("agent A: neurons")[0]
    rows = {
        line.split()[0]: line.split() for line in block.splitlines() if line.strip()[:4] in SETS
    }
    assert list(rows) == list(SETS)
    for s, name in enumerate(SETS):
        row = rows[name]
        rho = min(9, math.floor(10 * RULE[s]))  # docs/model.md §3.3, by hand
        assert float(row[1]) == pytest.approx(0.6 * RADIUS[s], rel=1e-3, abs=1e-9)
        assert int(row[2]) == rho and " ".join(row[3:-4]) == RULE_NAMES[rho]
        assert float(row[-4]) == pytest.approx(0.3 * 10 ** (-3 * (1 - ETA[s])), rel=1e-3)
        assert float(row[-3]) == pytest.approx(4 * GAIN[s], rel=1e-3, abs=1e-9)
        assert float(row[-2]) == pytest.approx(W0[s], rel=1e-3)
    assert [int(rows[n][-1]) for n in ("E->E", "I->E", "E->I", "I->I")] == [0, 1, 9, 0]
    assert int(rows["A->E"][-1]) == 0  # radius 0: no synapse even from terminals on a neuron
    neurons = text.split("agent A: neurons")[1].split("agent SC")[0]
    for pop, (a, b, t) in POPS.items():
        line = next(ln.split() for ln in neurons.splitlines() if ln.split()[:1] == [pop])
        assert float(line[1]) == pytest.approx(0.05 + 0.95 * a, rel=1e-3)
        assert float(line[2]) == pytest.approx(1 + 9 * b, rel=1e-3)
        assert float(line[3]) == pytest.approx(t, rel=1e-3, abs=1e-9)
    links = text.split("links: axon terminals")[1].split("species")[0]
    active = {ln.split()[0]: ln.split()[-3:] for ln in links.splitlines() if "->" in ln}
    assert active == {"distance->A": ["8", "of", "8"], "light->A": ["0", "of", "8"],
                      "A->SC": ["4", "of", "9"]}  # fmt: skip


def test_cli_inspect_names_every_agent_link_and_species(champion_file: Path) -> None:
    result = CliRunner().invoke(app, ["inspect", str(champion_file)])
    assert result.exit_code == 0, result.output
    out = result.output
    for agent in ("A", "SC"):
        assert f"agent {agent} (E" in out and f"agent {agent}: neurons" in out
    for link in ("distance->A", "light->A", "A->SC"):
        assert link in out
    species = out.split("species")[-1]
    for name in ("top", "G", "A", "SC", "distance->A", "light->A", "A->SC"):
        assert name in species
    assert "new" in species and "re-evaluation score" in out


def test_cli_inspect_refuses_a_missing_champion(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "no such champion file or run directory" in result.output
