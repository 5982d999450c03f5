"""Two stages end to end: a run, then a redesign on top of it. The frozen species are
bit-identical to the first run's champion, seeded ones start from its final population, the
champion replays, and the CLI refuses to overwrite a finished run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiment_cases import STAGE_1, STAGE_2, write
from hcce import store
from hcce.cli import app
from hcce.experiments import replay as rp
from hcce.experiments.runner import run_experiment


@pytest.fixture(scope="module")
def stages(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    files = tmp_path_factory.mktemp("files")
    run_experiment(write(files, "s1", STAGE_1), root / "s1")
    run_experiment(write(files, "s2", STAGE_2), root / "s2")
    return root


def test_frozen_species_are_bit_identical_to_the_source_champion(stages: Path) -> None:
    source = store.load_champion(stages / "s1")
    final = store.RunDir.open(stages / "s2").load_latest().arrays
    for name in ("A", "distance->A", "light->A"):
        frozen = final[f"population/{name}"]
        assert frozen.shape == (1, source.genomes[name].size)
        assert np.array_equal(frozen[0], source.genomes[name])  # bit for bit
    assert np.array_equal(
        final["population/G"], np.zeros((1, 3), dtype=final["population/G"].dtype)
    )
    champion = store.load_champion(stages / "s2")
    for name in ("A", "distance->A", "light->A"):
        assert np.array_equal(champion.genomes[name], source.genomes[name])


def test_seeded_species_start_from_the_source_population(stages: Path) -> None:
    s1_final = store.RunDir.open(stages / "s1").load_latest().arrays["population/SC"]
    s2_first = store.RunDir.open(stages / "s2").load_checkpoint(1).arrays["population/SC"]
    assert np.array_equal(s2_first, s1_final)  # epoch 1 is evaluated before any variation


def test_champion_replays_with_and_without_lesion(stages: Path) -> None:
    champ = rp.load(str(stages / "s2"))
    plain = rp.replay(champ, "os", lifetimes=3, backend="jax")
    assert plain.trial_correct.shape == (3, 1)
    assert plain.trace["pos"].shape == (80, 3, 2)
    silenced = rp.replay(champ, "os", lifetimes=3, lesion=("SC",), backend="jax", trace=True)
    pos = silenced.trace["pos"]
    assert np.array_equal(pos[:40], np.broadcast_to(pos[:1], pos[:40].shape))  # never moves
    with pytest.raises(ValueError, match="lesion 'VTA': no such agent"):
        rp.replay(champ, "os", lifetimes=1, lesion=("VTA",))


def test_cli_replay_json_and_refusals(stages: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["replay", str(stages / "s2"), "--task", "ss", "--lifetimes",
                                 "2", "--brain", "jax", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    numbers = json.loads(result.output.strip().splitlines()[-1])
    assert numbers["task"] == "ss" and len(numbers["trial_success"]) == 1
    assert set(numbers["measures"]) >= {"E_tr", "E_r", "progress"}
    again = runner.invoke(app, ["run", str(write(tmp_path, "s1", STAGE_1)), "--out",
                                str(stages / "s1")])  # fmt: skip
    assert again.exit_code == 2 and "finished" in again.output
    assert "Traceback" not in again.output
    assert store.RunDir.open(stages / "s1").status == "finished"


def test_missing_source_run_is_a_clear_error(tmp_path: Path) -> None:
    runner = CliRunner()
    path = write(tmp_path, "s2", STAGE_2)
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "alone" / "s2")])
    assert result.exit_code == 2
    assert "source run 's1': no run directory" in result.output


def test_a_champion_without_its_experiment_is_named_for_replay_and_as_a_source(
    stages: Path, tmp_path: Path
) -> None:
    from hcce.brain.model import model_to_dict
    from hcce.experiments.runner import champion_source

    champ = rp.load(str(stages / "s1"))
    bare = store.save_champion(  # genomes, model, seed and name, but not the experiment's text
        tmp_path / "bare.npz", champ.genomes, model_to_dict(champ.experiment.model), seed=0,
        experiment="s1",
    )  # fmt: skip
    with pytest.raises(rp.ExperimentError, match="records no experiment to replay"):
        rp.load(str(bare))
    with pytest.raises(rp.ExperimentError, match="name the CG members of source 's1'"):
        champion_source("s1", bare)
