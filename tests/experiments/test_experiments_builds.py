"""A run knows its build class: recorded at the start and by every resume, a resume on another
one refused unless allowed (and then recorded), older records read as "build unknown"."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiment_cases import STAGE_1, write
from hcce import store
from hcce.brain import build_class as builds
from hcce.cli import app
from hcce.xla_setup import xla_isa

REPO = Path(__file__).resolve().parents[2]


def _stopped_run(tmp_path: Path, name: str) -> Path:
    """A run of the tiny stage killed after its first epoch."""
    from hcce.experiments.runner import run_experiment

    def stop(*_args, **_kwargs):
        raise KeyboardInterrupt

    out = tmp_path / name
    with pytest.raises(KeyboardInterrupt):
        run_experiment(write(tmp_path, "s1", STAGE_1), out, on_epoch=stop)
    return out


def _edit_run_json(out: Path, change) -> None:
    info = json.loads((out / "run.json").read_text())
    change(info)
    (out / "run.json").write_text(json.dumps(info))


def test_resume_on_another_build_is_refused_unless_allowed(tmp_path: Path) -> None:
    out = _stopped_run(tmp_path, "run")
    run = store.RunDir.open(out)
    assert run.info["format_version"] == 2
    recorded = run.build
    assert recorded == builds.build_class(recorded["brain"])  # this process, this build
    assert recorded["xla_isa"] == xla_isa() and recorded["jax"]

    other = "AVX2" if xla_isa() == "AVX512" else "AVX512"  # not this host's, whichever it is

    def other_machine(info):  # as if the first epoch had run on another machine's build
        info["backend"]["build"]["xla_isa"] = other
        info["backend"]["build"]["cpu"] = "some other CPU"

    _edit_run_json(out, other_machine)
    refused = CliRunner().invoke(app, ["resume", str(out)])
    assert refused.exit_code == 2
    line = refused.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert f"xla_isa: {other} -> {xla_isa()}" in line and "--allow-other-build" in line
    assert "cpu" not in line  # the CPU model is recorded, not compared
    assert not store.RunDir.open(out).info["resumes"]  # nothing written
    allowed = CliRunner().invoke(app, ["resume", str(out), "--allow-other-build"])
    assert allowed.exit_code == 0, allowed.output
    done = store.RunDir.open(out)
    assert done.status == "finished"
    (entry,) = done.info["resumes"]
    assert entry["build"] == recorded and entry["build_changed"] == [
        f"xla_isa: {other} -> {xla_isa()}"
    ]
    assert done.build == recorded
    champion = json.loads((out / "champion.json").read_text())
    assert champion["meta"]["build"] == recorded


def test_resume_under_another_env_step_is_refused_unless_allowed(tmp_path: Path) -> None:
    # A run keeps the step outside the brain it began with: a default that changes later
    # (or another --set) must not switch a run half-way without a word.
    out = _stopped_run(tmp_path, "env")
    assert store.RunDir.open(out).info["backend"]["env"] == "xla"  # the experiment's default

    def began_native(info):
        info["backend"]["env"] = "native"

    _edit_run_json(out, began_native)
    refused = CliRunner().invoke(app, ["resume", str(out)])
    assert refused.exit_code == 2
    line = refused.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "env step: native -> xla" in line and "--allow-other-build" in line
    assert not store.RunDir.open(out).info["resumes"]  # nothing written
    allowed = CliRunner().invoke(app, ["resume", str(out), "--allow-other-build"])
    assert allowed.exit_code == 0, allowed.output
    (entry,) = store.RunDir.open(out).info["resumes"]
    assert entry["env"] == "xla" and entry["build_changed"] == ["env step: native -> xla"]


def test_a_copy_keeps_the_env_step_its_source_last_ran(tmp_path: Path) -> None:
    # A run begun under native and resumed (allowed) under xla: its copy goes on under xla
    # without a word, and is refused under native, its start's step.
    out = _stopped_run(tmp_path, "src")

    def resumed_under_xla(info):
        info["backend"]["env"] = "native"
        info["resumes"] = [{"env": "xla", "build": info["backend"]["build"]}]

    _edit_run_json(out, resumed_under_xla)
    copy = tmp_path / "copy"
    result = CliRunner().invoke(app, ["resume", str(out), "--out", str(copy), "--epochs", "2"])
    assert result.exit_code == 0, result.output
    info = store.RunDir.open(copy).info
    assert info["backend"]["env"] == "xla" and info["status"] == "finished"
    (entry,) = info["resumes"]
    assert entry["env"] == "xla" and entry["build_changed"] is None


def test_the_env_step_a_run_records_is_its_latest_resumes() -> None:
    recorded_env = store.latest_env
    assert recorded_env({"backend": {"build": {}}}) == "xla"  # before the native step existed
    assert recorded_env({"backend": {"env": "native"}}) == "native"
    later = {"backend": {"env": "native"}, "resumes": [{"env": "xla"}, {"build": {}}]}
    assert recorded_env(later) == "xla"


def test_an_older_run_without_a_build_record_goes_on(tmp_path: Path) -> None:
    out = _stopped_run(tmp_path, "old")

    def version_1(info):
        info["format_version"] = 1
        del info["backend"]["build"]

    _edit_run_json(out, version_1)
    assert store.RunDir.open(out).build is None
    result = CliRunner().invoke(app, ["resume", str(out)])
    assert result.exit_code == 0, result.output
    assert "build unknown" in result.output
    run = store.RunDir.open(out)
    assert run.info["format_version"] == 2 and run.build["brain"] == "jax"


def test_the_archive_and_the_shipped_champions_read_as_build_unknown() -> None:
    from hcce.experiments import replay as rp

    archived = store.RunDir.open(REPO / "archive" / "redesign-pm-t12")
    assert archived.info["format_version"] == 1 and archived.build is None
    assert archived.latest_checkpoint() is not None
    for name in store.shipped_champions():
        champ = rp.load(name)
        assert rp.champion_build(champ) is None, name
        assert builds.describe(rp.champion_build(champ)) == "build unknown"


def test_differences_name_each_field_but_the_cpu() -> None:
    a = {"brain": "native", "kernel": {"isa": "x86-64-v3", "lanes": 8}, "cpu": "A", "jax": "1"}
    b = {"brain": "native", "kernel": {"isa": "x86-64-v4", "lanes": 8}, "cpu": "B", "jax": "2"}
    assert builds.differences(a, b) == ["kernel.isa: x86-64-v3 -> x86-64-v4", "jax: 1 -> 2"]
    assert builds.differences(a, {**a, "cpu": "C"}) == []
    assert builds.differences(None, b) == []
    assert builds.differences({"brain": "jax"}, {"brain": "jax", "xla_isa": "AVX2"}) == [
        "xla_isa: None -> AVX2"
    ]
    line = builds.describe({**b, "kernel": {**b["kernel"], "compiler": "g++ 12"}})
    assert line.startswith("native x86-64-v4 kernel (8 lanes, g++ 12)") and "on B" in line


def test_xla_isa_is_the_widest_the_host_has_or_the_cap() -> None:
    avx512 = frozenset({"sse4_2", "avx", "avx2", "avx512f"})
    assert xla_isa(avx512, "") == "AVX512"
    assert xla_isa(frozenset({"sse4_2", "avx", "avx2"}), "") == "AVX2"
    assert xla_isa(avx512, "--xla_cpu_max_isa=AVX2 --foo") == "AVX2"
    assert xla_isa(frozenset({"avx", "sse4_2"}), "--xla_cpu_max_isa=avx512") == "AVX"
    assert xla_isa(frozenset(), "") == "unknown"


def test_replay_and_criteria_say_what_they_ran_on() -> None:
    result = CliRunner().invoke(app, ["replay", "motor", "--lifetimes", "1", "--json"])
    assert result.exit_code == 0, result.output
    numbers = json.loads(result.output)
    assert numbers["build"]["brain"] in ("native", "jax") and numbers["champion_build"] is None
    assert np.isfinite(numbers["measures"]["E_tr"])
