"""Experiments that compose: extends, replace, --set, the resolved text, names, list, errors."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from experiment_cases import STAGE_1, write
from hcce import store
from hcce.cli import app
from hcce.errors import HcceError
from hcce.experiments import compose
from hcce.experiments.runner import resolve_experiment
from hcce.experiments.spec import ExperimentError, experiment_from_text

BEFORE = json.loads((Path(__file__).parent / "builtin_resolved.json").read_text())
NATIVE_ENV = ("redesign-pm-t12", "redesign-pm-t12-m1-free")  # and no other builtin
SAME = ("name", "description", "epochs", "seed", "model", "world", "tasks", "measures")


def _semantic(exp) -> dict:
    return {f: getattr(exp, f) for f in (*SAME, "species", "evaluation")}


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_every_builtin_resolves_to_the_experiment_it_was(name: str) -> None:
    # The files before they became bases and overlays, as parsed then, against now.
    before = experiment_from_text(compose.dumps(BEFORE[name]), f"{name} (before)")
    now = resolve_experiment(name)
    data = compose.resolve(name).data
    if name in NATIVE_ENV:  # the one change since: the shipped stage 2's native env step
        assert now.evaluation.env == data["evaluation"].pop("env") == "native"
        now = dataclasses.replace(now, evaluation=before.evaluation)
    assert _semantic(now) == _semantic(before)
    if name.startswith("demo-") and name != "demo-motor":
        # the one difference in the tables: the default lifetimes = 1, now said explicitly
        assert data["evaluation"].pop("lifetimes") == 1
    assert json.dumps(data) == json.dumps(BEFORE[name])  # key order too


def test_only_the_bases_do_not_extend() -> None:
    folder = Path(compose.__file__).parent / compose.BUILTIN
    bases = [p.stem for p in sorted(folder.glob("*.toml")) if "\nextends" not in p.read_text()]
    assert bases == ["motor", "redesign", "wm-ss"]
    for path in folder.glob("*.toml"):
        if path.stem not in bases:  # an overlay says why it differs, at its top
            assert path.read_text().startswith("# "), path.name


def _files(tmp_path: Path, overlay: str) -> Path:
    write(tmp_path, "base", STAGE_1)
    return write(tmp_path, "over", overlay)


def test_an_overlay_merges_tables_and_replaces_the_rest(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    write(tmp_path, "base", STAGE_1)
    over = write(
        tmp_path / "sub",
        "over",
        'extends = "../base.toml"\nepochs = 5\n[world]\ntrials = 3\n'
        '[model]\nlinks = ["distance->A", "light->A", "A->SC"]\n',
    )
    exp = resolve_experiment(over)
    base = resolve_experiment(tmp_path / "base.toml")
    assert exp.name == "over" and exp.epochs == 5 and exp.world.trials == 3
    assert exp.world.pair_steps == base.world.pair_steps == 40  # the rest of [world] kept
    assert exp.bases == (str(tmp_path / "sub" / "../base.toml"),)
    again = tomllib.loads(exp.text)  # the resolved text stands alone
    assert "extends" not in again and again["epochs"] == 5
    assert _semantic(experiment_from_text(exp.text, "resolved")) == _semantic(exp)


def test_replace_drops_what_the_base_had(tmp_path: Path) -> None:
    base = resolve_experiment(write(tmp_path, "base", STAGE_1))
    merged = _files(tmp_path, 'extends = "base.toml"\n[tasks]\nother = "os"\n')
    assert list(compose.resolve(str(merged)).data["tasks"]) == [*base.tasks, "other"]
    over = _files(tmp_path, 'extends = "base.toml"\nreplace = ["tasks"]\n[tasks]\nother = "os"\n')
    assert list(compose.resolve(str(over)).data["tasks"]) == ["other"]


def test_unknown_keys_are_named_where_they_were_written(tmp_path: Path) -> None:
    over = _files(tmp_path, 'extends = "base.toml"\n\n[world]\ntrails = 3\n')
    with pytest.raises(ExperimentError, match=r"over\.toml:4: unknown world setting 'trails'"):
        resolve_experiment(over)
    over = _files(tmp_path, 'extends = "base.toml"\n[species.S1]\nsizes = 3\n')
    with pytest.raises(ExperimentError, match=r"over\.toml:2: species 'S1': unknown key 'sizes'"):
        resolve_experiment(over)
    over = _files(tmp_path, 'extends = "base.toml"\nepochs = -1\n')
    with pytest.raises(ExperimentError, match=r"over\.toml:2: epochs must be an integer >= 0"):
        resolve_experiment(over)
    with pytest.raises(ExperimentError, match=r"set:1: epochs must be"):
        resolve_experiment(tmp_path / "base.toml", ["epochs=-2"])


def test_set_values_are_toml(tmp_path: Path) -> None:
    path = write(tmp_path, "base", STAGE_1)
    exp = resolve_experiment(
        path, ["world.trials=2", "evaluation.backend=jax", 'description="a b"', "epochs = 7"]
    )
    assert exp.world.trials == 2 and exp.evaluation.backend == "jax"
    assert exp.description == "a b" and exp.epochs == 7
    assert exp.sets == (
        "world.trials=2",
        "evaluation.backend=jax",
        'description="a b"',
        "epochs = 7",
    )
    assert "# --set world.trials=2" in exp.text
    data = compose.resolve(str(path), ['species."A->SC".size=9']).data
    assert data["species"]["A->SC"]["size"] == 9
    for bad in ("world.trials", "=3", "a..b=1"):
        with pytest.raises(ExperimentError):
            resolve_experiment(path, [bad])


def test_a_cycle_of_bases_is_refused(tmp_path: Path) -> None:
    write(tmp_path, "a", 'extends = "b.toml"\n')
    write(tmp_path, "b", 'extends = "a.toml"\n')
    with pytest.raises(ExperimentError, match="extends itself"):
        resolve_experiment(tmp_path / "a.toml")


toml_keys = st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), min_size=1)
scalars = (
    st.integers(-(2**63), 2**63 - 1)
    | st.floats(allow_nan=False)
    | st.booleans()
    | st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)))
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3), max_leaves=6)
tables = st.recursive(
    st.dictionaries(toml_keys, values, max_size=4),
    lambda inner: st.dictionaries(toml_keys, values | inner, max_size=3),
    max_leaves=12,
)


@given(tables)
def test_the_resolved_text_reads_back_as_the_tables(data: dict) -> None:
    assert tomllib.loads(compose.dumps(data)) == data


def test_cli_run_with_set_and_an_overlay_file(tmp_path: Path) -> None:
    base = write(tmp_path, "s1", STAGE_1)
    over = write(tmp_path, "mine", f'extends = "{base}"\nepochs = 1\n')
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", str(over), "--out", str(out), "--set", "seed=3"])
    assert result.exit_code == 0, result.output
    run = store.RunDir.open(out)
    assert run.seed == 3 and run.name == "mine"
    assert run.info["meta"]["bases"] == [str(base)] and run.info["meta"]["sets"] == ["seed=3"]
    config = tomllib.loads(run.config_text)
    assert "extends" not in config and config["seed"] == 3 and config["epochs"] == 1
    record = json.loads((out / "champion.json").read_text())
    assert record["meta"]["experiment_text"] == run.config_text
    # a copy goes on under a change, recorded; the run itself takes no --set
    refused = CliRunner().invoke(app, ["resume", str(out), "--set", "epochs=2"])
    assert refused.exit_code == 2 and "--out" in refused.stderr
    copy = tmp_path / "copy"
    result = CliRunner().invoke(
        app, ["resume", str(out), "--out", str(copy), "--set", "epochs=2", "--epochs", "2"]
    )
    assert result.exit_code == 0, result.output
    forked = store.RunDir.open(copy)
    assert forked.info["forked_from"]["changes"] == ["epochs=2"]
    assert tomllib.loads(forked.config_text)["epochs"] == 2 and forked.status == "finished"


def test_hcce_list_names_every_shipped_thing() -> None:
    result = CliRunner().invoke(app, ["list"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    for name in compose.builtin_names():
        (line,) = [ln for ln in lines if ln.split() and ln.split()[0] == name and "Stage" in ln]
        layers = compose.layers_of(f"shipped:{name}")
        assert ("extends" in line) == (len(layers) > 1)
    for name in store.shipped_champions():
        assert any(ln.split()[:1] == [name] and "hcce run" in ln for ln in lines), name
    assert any("redesign" in ln and "older name of redesign-pm-t12" in ln for ln in lines)
    assert any(ln.split()[:1] == ["paper-chain"] and "motor -> wm-ss" in ln for ln in lines)


def test_shipped_names_are_never_silently_shadowed(tmp_path: Path, monkeypatch) -> None:
    from hcce.experiments import replay as rp

    assert rp.load("redesign").experiment.name == "redesign-pm-t12"  # the old name, an alias
    monkeypatch.chdir(tmp_path)
    (tmp_path / "redesign").mkdir()
    with pytest.raises(HcceError, match=r"both \./redesign and a shipped champion"):
        rp.load("redesign")
    assert rp.load("shipped:redesign").experiment.name == "redesign-pm-t12"
    (tmp_path / "motor").write_text(STAGE_1)
    with pytest.raises(ExperimentError, match=r"both the file \./motor and a shipped"):
        resolve_experiment("motor")
    assert resolve_experiment("shipped:motor").name == "motor"
    assert resolve_experiment("./motor").name == "s1"


def test_input_errors_are_hcce_errors_and_bugs_are_not(monkeypatch) -> None:
    from hcce import coevo, parallel
    from hcce.brain.model import ModelFileError
    from hcce.neural.native import NativeUnavailable
    from hcce.world.config import WorldConfigError

    for error in (ExperimentError, store.StoreError, coevo.CoevoError, ModelFileError,
                  NativeUnavailable, WorldConfigError, parallel.BackendError):  # fmt: skip
        assert issubclass(error, HcceError), error
    bad = CliRunner().invoke(app, ["validate", "no-such-experiment"])
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr

    def bug(*_args, **_kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr("hcce.experiments.runner.resolve_experiment", bug)
    crashed = CliRunner().invoke(app, ["validate", "motor"])
    assert crashed.exit_code == 1 and isinstance(crashed.exception, ValueError)
    assert not isinstance(crashed.exception, HcceError)
