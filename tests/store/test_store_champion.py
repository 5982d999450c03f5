"""Champion files: round trip, resolution (file, run directory, shipped name), bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hcce import coevo, store
from hcce.coevo.toys import separable_evaluator, separable_targets
from hcce.experiments.loop import evolve
from hcce.store import RunDir, StoreError, champion_path, load_champion, save_champion
from hcce.store import champion as champion_mod

MODEL = '[agents.PFC]\ngrid = [6, 6]\n[links."PPC->PFC"]\nsource = "PPC"\n'


def _genomes(rng) -> dict:
    return {"PFC": rng.random(36), "PPC_PFC": rng.random(50), "CG2": np.array([3, 1, 4])}


def test_round_trip(tmp_path, rng) -> None:
    genomes = _genomes(rng)
    path = save_champion(
        tmp_path / "c" / "best.npz",
        genomes,
        MODEL,
        seed=11,
        experiment="wm-ss",
        reevaluation={"score": 0.75, "lifetime_scores": [0.5, 1.0]},
        ids={"PFC": 3},
        meta={"note": "x"},
    )
    assert path == tmp_path / "c" / "best.npz" and path.with_suffix(".json").is_file()
    for ref in (path, path.with_suffix(".json"), tmp_path / "c" / "best"):
        ch = load_champion(ref)
        assert list(ch.genomes) == list(genomes)
        for k, g in genomes.items():
            assert ch.genomes[k].dtype == g.dtype and np.array_equal(ch.genomes[k], g)
            assert not ch.genomes[k].flags.writeable
        assert ch.model == MODEL and ch.model_spec()["agents"]["PFC"]["grid"] == [6, 6]
        assert (ch.seed, ch.experiment, ch.ids, ch.meta) == (11, "wm-ss", {"PFC": 3}, {"note": "x"})
        assert ch.reevaluation == {"score": 0.75, "lifetime_scores": [0.5, 1.0]}
        assert ch.record["format_version"] == 1 and ch.record["hcce_version"] == "0.1.0"
        assert "commit" in ch.record
    with np.load(path, allow_pickle=False) as z:  # plain data
        assert sorted(z.files) == sorted(genomes)
    # a model given as a dict is kept as one
    save_champion(tmp_path / "d.npz", genomes, {"agents": {"PM": {}}}, seed=1, experiment="e")
    assert load_champion(tmp_path / "d.npz").model_spec() == {"agents": {"PM": {}}}


def test_run_champion_from_the_engine(tmp_path) -> None:
    species = [
        coevo.cg("top", 6, ["A", "B"], fitness={"task": "score"}),
        coevo.ps("A", 5, 3),
        coevo.ps("B", 4, 2),
    ]
    engine = coevo.make_engine(species)
    evaluate = separable_evaluator(separable_targets({"A": 3, "B": 2}, 1), jitter=0.1)
    with RunDir.create(tmp_path / "run", "x = 1", "toy", seed=5) as run:
        state, _ = evolve(engine, evaluate, 3, run=run)
        champ = coevo.select_champion(engine, state, evaluate, n_candidates=3, n_lifetimes=4)
        store.save_coevo_champion(run, champ, MODEL, meta={"epochs": 3})
        run.finish({"champion_score": champ.score})
    loaded = load_champion(tmp_path / "run")
    assert champion_path(tmp_path / "run") == tmp_path / "run" / "champion.npz"
    assert loaded.seed == 5 and loaded.experiment == "toy" and loaded.ids == champ.ids
    for name, g in champ.genomes.items():
        np.testing.assert_array_equal(loaded.genomes[name], g)
    assert loaded.reevaluation["score"] == champ.score
    assert loaded.reevaluation["lifetime_scores"] == champ.lifetime_scores.tolist()
    with pytest.raises(StoreError, match="holds a finished run; refusing to change its champion"):
        save_champion(tmp_path / "run", champ.genomes, MODEL, seed=5, experiment="toy")


def test_shipped_champions_by_name(tmp_path, rng, monkeypatch) -> None:
    real = champion_mod._package_dir()
    assert real.joinpath("README.md").is_file()
    for name in store.shipped_champions():  # each shipped champion is a real, verified file
        assert load_champion(name).genomes
    save_champion(tmp_path / "wm-ss.npz", _genomes(rng), MODEL, seed=2, experiment="wm-ss")
    monkeypatch.setattr(champion_mod, "_package_dir", lambda: tmp_path)
    assert store.shipped_champions() == ["wm-ss"]
    assert champion_path("wm-ss") == tmp_path / "wm-ss.npz"
    assert load_champion("wm-ss").experiment == "wm-ss"
    with pytest.raises(StoreError, match=r"^redesign: no champion file, .*\(shipped: wm-ss\)$"):
        load_champion("redesign")


def _saved(tmp_path, rng):
    path = save_champion(tmp_path / "c.npz", _genomes(rng), MODEL, seed=2, experiment="e")
    return path, path.with_suffix(".json")


def test_bad_champion_files_are_named(tmp_path, rng) -> None:
    path, rec = _saved(tmp_path, rng)
    data = path.read_bytes()
    path.write_bytes(data[:-30])
    with pytest.raises(StoreError, match=r"c.npz: checksum mismatch"):
        load_champion(path)
    path.write_bytes(data)
    obj = json.loads(rec.read_text())
    obj["format_version"] = 7
    rec.write_text(json.dumps(obj))
    with pytest.raises(StoreError, match=r"c.json: corrupt champion record"):  # seal broken
        load_champion(path)
    rec.write_text(json.dumps(store.atomic.seal({k: v for k, v in obj.items()})))
    with pytest.raises(StoreError, match=r"c.json: champion format version 7"):
        load_champion(path)
    rec.unlink()
    with pytest.raises(StoreError, match=r"c.json: champion record is missing"):
        load_champion(path)
    with pytest.raises(StoreError, match=r"nothing.npz: no such champion file"):
        load_champion(tmp_path / "nothing.npz")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(StoreError, match=r"x.txt: a champion file ends in .npz or .json"):
        load_champion(tmp_path / "x.txt")
    with (
        RunDir.create(tmp_path / "run", "x = 1", "toy", seed=5),
        pytest.raises(StoreError, match=r"run: run has no champion yet"),
    ):
        champion_path(tmp_path / "run")


def test_bad_champion_input_is_refused(tmp_path) -> None:
    with pytest.raises(StoreError, match="needs its seed and experiment"):
        save_champion(tmp_path / "c.npz", {"A": np.zeros(2)}, MODEL)
    with pytest.raises(StoreError, match="malformed TOML"):
        save_champion(tmp_path / "c.npz", {"A": np.zeros(2)}, "x = ", seed=1, experiment="e")
    with pytest.raises(StoreError, match="dtype object"):
        save_champion(tmp_path / "c.npz", {"A": [None]}, MODEL, seed=1, experiment="e")
    with pytest.raises(StoreError, match=r"must be a directory or end in \.npz"):
        save_champion(tmp_path / "c.pkl", {"A": np.zeros(2)}, MODEL, seed=1, experiment="e")
    assert list(tmp_path.iterdir()) == []
