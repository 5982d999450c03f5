"""Studies: stop at success, test on a stream of its own, resume after a kill equals an
uninterrupted study, rates with Wilson intervals (hand-computed), the CLI report."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiment_cases import stage_texts, tiny_study, write
from hcce import store
from hcce.cli import app
from hcce.experiments import study as st
from hcce.experiments.spec import ExperimentError


def _study(tmp_path: Path, seeds=(1, 2), epochs: int = 4) -> st.Study:
    s1, s2 = stage_texts("q", trials=1, pattern_measures=True)
    one, two = write(tmp_path, "q1", s1), write(tmp_path, "q2", s2)
    # a leading blank line: the error lines test_bad_study_files expects ("tiny-study.toml:3")
    text = (
        "\n"
        + tiny_study("tiny", seeds, "q1", one, epochs)
        + f"""[[stage]]
name = "q2"
experiment = "{two}"
sources = {{ q1 = "stage:q1" }}
criterion = 2
epochs = 2
trials = 1
"""
    )
    return st.study_from_text(text, str(write(tmp_path, "tiny-study", text)))


def _pass_from_epoch(monkeypatch, first: int, calls: list) -> None:
    """Checks pass from epoch ``first`` on (tests pass too); every call recorded."""
    real = st.success_checks

    def fake(champion, stage, lifetimes, seed, backend="auto", thresholds=None, require=()):
        real_checks = real(champion, stage, lifetimes, seed, backend, require=require)
        epoch = (seed - st.CHECK_BASE) % 1000 if seed < st.TEST_BASE else None
        calls.append((stage, seed, epoch))
        ok = epoch is None or epoch >= first
        return [{**c, "passed": ok} for c in real_checks]

    monkeypatch.setattr(st, "success_checks", fake)


def test_a_run_stops_at_its_first_met_check_and_is_tested_apart(tmp_path, monkeypatch) -> None:
    calls: list = []
    _pass_from_epoch(monkeypatch, 4, calls)
    study = _study(tmp_path, seeds=(1,), epochs=9)
    results = st.run_study(study, tmp_path / "s", say=lambda _: None)
    first = results[0]
    assert first["stage"] == "q1" and first["stopped_by_check"] == 4 and first["epochs"] == 4
    assert first["checks"] == 2 and first["met"]  # checked at 2 (not met) and 4 (met)
    run = store.RunDir.open(tmp_path / "s" / "seed-1" / "q1")
    assert run.status == "finished" and run.checkpoints.epochs() == [4]  # last one kept
    check_seeds = {s for _, s, e in calls if e is not None}
    test_seeds = {s for _, s, e in calls if e is None}
    assert test_seeds == {st.test_seed(1)} and not check_seeds & test_seeds
    assert results[1]["stage"] == "q2"  # the chain went on from the same seed's q1
    q2 = store.RunDir.open(tmp_path / "s" / "seed-1" / "q2")
    assert q2.info["meta"]["source_dirs"]["q1"] == str(tmp_path / "s" / "seed-1" / "q1")


def test_a_budget_spent_unmet_is_a_recorded_failure(tmp_path) -> None:
    study = _study(tmp_path, seeds=(3,), epochs=2)
    (result,) = st.run_study(study, tmp_path / "s", say=lambda _: None)  # the chain stops
    assert result["met"] is False and result["stopped_by_check"] is None
    assert result["epochs"] == 2 and result["evaluations"] > 0
    rates = st.collect(study, tmp_path / "s")["rates"]
    assert rates["q1"] == {"met": 0, "runs": 1, "wilson95": list(st.wilson(0, 1))}
    assert rates["q2"]["runs"] == 0 and rates["chain"]["met"] == 0 and rates["chain"]["runs"] == 1


def test_a_killed_study_goes_on_to_the_uninterrupted_result(tmp_path, monkeypatch) -> None:
    _pass_from_epoch(monkeypatch, 4, [])
    study = _study(tmp_path, seeds=(2,), epochs=9)
    clean = st.run_study(study, tmp_path / "clean", say=lambda _: None)

    def killed(line: str) -> None:
        if "epoch 2: check" in line:
            raise KeyboardInterrupt  # after the check at epoch 2 is written

    with pytest.raises(KeyboardInterrupt):
        st.run_study(study, tmp_path / "killed", say=killed)
    again = st.run_study(study, tmp_path / "killed", say=lambda _: None)
    for a, b in zip(clean, again, strict=True):
        drop = {"study_seconds", "wall_seconds", "build"}
        assert {k: v for k, v in a.items() if k not in drop} == {
            k: v for k, v in b.items() if k not in drop
        }
    for stage in ("q1", "q2"):
        x = store.RunDir.open(tmp_path / "clean" / "seed-2" / stage).load_latest()
        y = store.RunDir.open(tmp_path / "killed" / "seed-2" / stage).load_latest()
        for name, array in x.arrays.items():
            assert np.array_equal(array, y.arrays[name], equal_nan=True), (stage, name)


def test_a_new_seed_on_an_edited_experiment_is_refused(tmp_path) -> None:
    # The study's seeds are draws of one pipeline: an experiment (or a base, or a shipped
    # default) edited between seeds would mix two without a word.
    study = _study(tmp_path, seeds=(3, 4), epochs=2)
    st.run_study(study, tmp_path / "s", seeds=[3], say=lambda _: None)
    q1 = tmp_path / "q1.toml"
    q1.write_text(q1.read_text().replace("pair_steps = 40", "pair_steps = 41"))
    with pytest.raises(ExperimentError, match="stage 'q1' now resolves to another experiment "
                       "than seed-3 ran") as caught:  # fmt: skip
        st.run_study(study, tmp_path / "s", seeds=[4], say=lambda _: None)
    assert "\n" not in str(caught.value)
    assert not (tmp_path / "s" / "seed-4" / "q1").exists()  # nothing started
    assert store.RunDir.open(tmp_path / "s" / "seed-3" / "q1").status == "finished"


def _edit_env(run_dir: Path, env: str) -> None:
    info = json.loads((run_dir / "run.json").read_text())
    info["backend"]["env"] = env
    (run_dir / "run.json").write_text(json.dumps(info))


def test_a_study_never_goes_on_under_another_env_step(tmp_path, monkeypatch) -> None:
    # A default changed in the code leaves every config.toml as it was: the env step each
    # seed's run.json records is what tells the pipelines apart, for a new seed and a resume.
    study = _study(tmp_path, seeds=(3, 4, 5), epochs=2)
    st.run_study(study, tmp_path / "s", seeds=[3], say=lambda _: None)
    _edit_env(tmp_path / "s" / "seed-3" / "q1", "native")
    with pytest.raises(ExperimentError, match="would run under the env step 'xla', seed-3 ran "
                       "under 'native'"):  # fmt: skip
        st.run_study(study, tmp_path / "s", seeds=[4], say=lambda _: None)
    assert not (tmp_path / "s" / "seed-4" / "q1").exists()
    _edit_env(tmp_path / "s" / "seed-3" / "q1", "xla")

    def killed(line: str) -> None:
        if "epoch 2: check" in line:
            raise KeyboardInterrupt

    _pass_from_epoch(monkeypatch, 99, [])
    longer = _study(tmp_path, seeds=(3, 4, 5), epochs=4)
    with pytest.raises(KeyboardInterrupt):
        st.run_study(longer, tmp_path / "k", seeds=[5], say=killed)
    _edit_env(tmp_path / "k" / "seed-5" / "q1", "native")  # as if begun under native
    with pytest.raises(ExperimentError, match=r"env step: native -> xla.*code the study began"):
        st.run_study(longer, tmp_path / "k", seeds=[5], say=lambda _: None)
    assert store.RunDir.open(tmp_path / "k" / "seed-5" / "q1").status != "finished"


def test_a_study_goes_on_under_the_env_step_it_began_with(tmp_path, monkeypatch) -> None:
    # A shipped file that comes to name the native env step: a study begun under the XLA step
    # resumes its begun seeds and starts its new ones on the text its seeds began with, and
    # says so; a stage that sets the env step itself is refused instead.
    from hcce.experiments import evaluator

    # the study sees the step the text names, as under a native brain (the runs are JAX)
    monkeypatch.setattr(evaluator, "env_step_of", lambda exp, brain: exp.evaluation.env)
    _pass_from_epoch(monkeypatch, 99, [])
    study = _study(tmp_path, seeds=(3, 4, 5), epochs=4)
    st.run_study(study, tmp_path / "s", seeds=[3], say=lambda _: None)

    def killed(line: str) -> None:
        if "epoch 2: check" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        st.run_study(study, tmp_path / "s", seeds=[4], say=killed)
    q1 = tmp_path / "q1.toml"
    text = q1.read_text()
    assert text.count('backend = "jax"') == 1
    q1.write_text(text.replace('backend = "jax"', 'backend = "jax"\nenv = "native"'))
    for seed in (4, 5):  # a resume, then a new seed
        lines: list[str] = []
        st.run_study(study, tmp_path / "s", seeds=[seed], say=lines.append)
        said = f"seed {seed} q1: goes on under the env step 'xla' the study began with (seed-"
        assert any(ln.startswith(said) and "now names 'native'" in ln for ln in lines), lines
        run = store.RunDir.open(tmp_path / "s" / f"seed-{seed}" / "q1")
        assert run.status == "finished" and store.latest_env(run.info) == "xla"
        assert "env" not in tomllib.loads(run.config_text)["evaluation"]
    stage_set = 'set = ["evaluation.env=\\"native\\""]\n[[stage]]\nname = "q2"'
    explicit = study.text.replace('[[stage]]\nname = "q2"', stage_set)
    sets = st.study_from_text(explicit, str(write(tmp_path, "explicit", explicit)))
    assert sets.stages[0].sets == ('evaluation.env="native"',)
    shutil.copytree(tmp_path / "s" / "seed-3", tmp_path / "t" / "seed-3")
    with pytest.raises(ExperimentError, match="stage 'q1' now resolves to another experiment"):
        st.run_study(sets, tmp_path / "t", seeds=[4], say=lambda _: None)
    assert not (tmp_path / "t" / "seed-4" / "q1").exists()


def test_check_and_test_streams_are_disjoint() -> None:
    seeds = range(0, 50)
    checks = {st.check_seed(s, e) for s in seeds for e in range(1, st.MAX_EPOCHS + 1)}
    tests = {st.test_seed(s) for s in seeds}
    assert len(checks) == 50 * st.MAX_EPOCHS and not checks & tests


def test_wilson_interval_matches_hand_computed_values() -> None:
    assert st.wilson(0, 0) == (0.0, 1.0)
    for (k, n), (low, high) in {
        (8, 10): (0.4902, 0.9433),
        (0, 10): (0.0, 0.2775),
        (10, 10): (0.7225, 1.0),
        (5, 10): (0.2366, 0.7634),
        (1, 6): (0.0301, 0.5635),
    }.items():
        got = st.wilson(k, n)
        assert got == pytest.approx((low, high), abs=5e-5), (k, n)


def test_a_stage_without_stop_spends_its_budget_and_is_judged_as_motor(tmp_path) -> None:
    s1, _ = stage_texts("q", trials=1, pattern_measures=True)
    text = tiny_study("nostop", (5,), "q1", write(tmp_path, "q1", s1), 4)
    text = text.replace("criterion = 1", "criterion = 0\nstop = false")
    study = st.study_from_text(text, str(write(tmp_path, "nostop", text)))
    (result,) = st.run_study(study, tmp_path / "s", say=lambda _: None)
    assert result["epochs"] == 4 and result["checks"] == 0 and result["stopped_by_check"] is None
    assert not (tmp_path / "s" / "seed-5" / "q1.checks.json").exists()
    (judged,) = result["test"]["checks"]  # stage 0: every pair of every lifetime in an arm
    assert judged["name"] == "pairs_reach_an_arm" and judged["threshold"] == 1.0
    assert judged["passed"] == (judged["value"] >= 1.0) == result["met"]


def test_an_ungated_stage_lets_the_chain_go_on_and_the_chain_fail(tmp_path) -> None:
    study = _study(tmp_path, seeds=(3,), epochs=2)  # q1 unmet in 2 epochs (test above)
    text = study.text.replace("epochs = 2\n[[stage]]", "epochs = 2\ngate = false\n[[stage]]")
    study = st.study_from_text(text, str(write(tmp_path, "ungated", text)))
    first, second = st.run_study(study, tmp_path / "s", say=lambda _: None)
    assert not first["met"] and second["stage"] == "q2"  # q2 ran, seeded from the unmet q1
    rates = st.collect(study, tmp_path / "s")["rates"]
    assert rates["q2"]["runs"] == 1 and rates["chain"]["runs"] == 1
    assert rates["chain"]["met"] == 0  # whatever q2 did, the chain failed at q1


def test_a_hopeless_run_gives_up_and_is_a_tested_failure(tmp_path, monkeypatch) -> None:
    """From give_up's epoch on, a run whose best score so far is below the bound stops there:
    unmet, tested like any run, the chain ends; a run above the bound is not stopped."""
    calls: list = []
    real = st.success_checks

    def never(champion, stage, lifetimes, seed, backend="auto", thresholds=None, require=()):
        calls.append(seed)
        return [{**c, "passed": False} for c in real(champion, stage, lifetimes, seed, backend)]

    monkeypatch.setattr(st, "success_checks", never)  # no check or test passes
    base = _study(tmp_path, seeds=(1,), epochs=6).text
    text = base.replace("epochs = 6\n", "epochs = 6\ngive_up = { epoch = 3, below = 1.0 }\n", 1)
    study = st.study_from_text(text, str(write(tmp_path, "give-up", text)))
    assert study.stages[0].give_up == (3, 1.0)
    lines: list[str] = []
    (result,) = st.run_study(study, tmp_path / "s", say=lines.append)
    metrics = store.RunDir.open(tmp_path / "s" / "seed-1" / "q1").metrics().epochs()
    best = float(np.nanmax(metrics["best_score"]))
    assert best < 1.0 and result["best_score"] == best  # the tiny stage never scores 1
    assert result["gave_up_at"] == 3 and result["epochs"] == 3 and not result["met"]
    assert result["stopped_by_check"] is None and result["checks"] == 1  # the check at 2
    assert calls == [st.check_seed(1, 2), st.test_seed(1)]  # then tested on its own stream
    assert any("given up" in line for line in lines)
    assert st.met_label(result) == "no (gave up at 3)"
    assert st.collect(study, tmp_path / "s")["rates"]["chain"] == {
        "met": 0, "runs": 1, "wilson95": list(st.wilson(0, 1))
    }  # fmt: skip
    # a run whose best so far is at the bound is not stopped: the budget is spent
    monkeypatch.setattr(st, "_best_so_far", lambda _: 0.25)
    low = "epochs = 4\ngive_up = { epoch = 3, below = 0.25 }\n"
    study = st.study_from_text(base.replace("epochs = 6\n", low, 1), "low.toml")
    (result,) = st.run_study(study, tmp_path / "low", say=lambda _: None)
    assert result["gave_up_at"] is None and result["epochs"] == 4


def test_a_location_source_is_filled_in_per_seed(tmp_path) -> None:
    """A study can build on another study's runs seed by seed: ``{seed}`` in a location."""
    text = _study(tmp_path).text.replace('"stage:q1"', '"other/seed-{seed}/q1"')
    stage = st.study_from_text(text, str(tmp_path / "tiny-study.toml")).stages[1]
    assert st._stage_sources(tmp_path, 3, stage) == {"q1": "other/seed-3/q1"}
    text = text.replace("criterion = 2", 'criterion = 1\nrequire = ["drives_without_wm"]')
    assert st.study_from_text(text, "s.toml").stages[1].require == ("drives_without_wm",)
    chained = _study(tmp_path).stages[1]
    assert st._stage_sources(tmp_path, 3, chained) == {"q1": str(tmp_path / "seed-3" / "q1")}


def test_a_stage_1_bound_on_working_memory_reaches_its_checks(tmp_path, monkeypatch) -> None:
    text = _study(tmp_path).text.replace("epochs = 4\n", "epochs = 4\nwm_at_least = 0.25\n", 1)
    study = st.study_from_text(text, str(tmp_path / "tiny-study.toml"))
    assert [s.wm_at_least for s in study.stages] == [0.25, 0.0]
    seen = []

    def fake(champion, stage, lifetimes, seed, thresholds, require):
        seen.append(thresholds.wm_at_least)
        return [{"passed": True}]

    monkeypatch.setattr(st, "success_checks", fake)
    assert st._judge(None, study.stages[0], 2, 5)["met"] and seen == [0.25]


def test_bad_study_files_are_named(tmp_path) -> None:
    good = _study(tmp_path).text
    for old, new, match in (
        ("seeds = [1, 2]", "seeds = [1, 1]", "distinct"),
        ("criterion = 2", "criterion = 5", "criterion must be 0, 1 or 2"),
        ('"stage:q1"', '"stage:q9"', "no earlier stage 'q9'"),
        ("[test]", "[test]\nfoo = 1", r"\[test\]"),
        ('name = "tiny"', 'nme = "tiny"', "tiny-study.toml:3: unknown study key 'nme'"),
        ("trials = 1", 'trials = 1\nstop = "no"', "stop must be true or false"),
        ('"stage:q1"', '"runs/seed-{sed}/q1"', "the only placeholder a location takes is {seed}"),
        ("trials = 1", 'trials = 1\nrequire = ["drives_without_wm"]', "nothing for criterion 2"),
        ("trials = 1", "trials = 1\ngive_up = { epoch = 3 }", "give_up must be"),
        ("trials = 1", "trials = 1\ngive_up = { epoch = 3, below = 2 }", "0 < X <= 1"),
        ("trials = 1", "trials = 1\ngive_up = { epoch = 0, below = 0.1 }", "give_up epoch"),
        ("trials = 1", "trials = 1\nwm_at_least = 0.2", "bounds criterion 1's E_wm, not 2's"),
        (
            "trials = 1",
            "trials = 1\nwm_at_least = 1.5",
            r"wm_at_least must be a number in \[0, 1\)",
        ),
    ):
        with pytest.raises(ExperimentError, match=match):
            st.study_from_text(good.replace(old, new), str(tmp_path / "tiny-study.toml"))


def test_cli_report_json_and_csv(tmp_path) -> None:
    study = _study(tmp_path, seeds=(4,), epochs=2)
    result = CliRunner().invoke(
        app, ["study", "run", study.source, "--out", str(tmp_path / "s"), "--stage", "q1"]
    )
    assert result.exit_code == 0, result.output
    report = CliRunner().invoke(
        app,
        ["study", "report", str(tmp_path / "s"), "--json", "--csv", str(tmp_path / "r.csv"),
         "--html", str(tmp_path / "r.html")],
    )  # fmt: skip
    assert report.exit_code == 0, report.output
    data = json.loads(report.output)
    assert data["rates"]["q1"]["runs"] == 1 and len(data["results"]) == 1
    assert (tmp_path / "r.csv").read_text().splitlines()[0].startswith("seed,stage,met")
    assert "Success rates" in (tmp_path / "r.html").read_text()
    other = CliRunner().invoke(app, ["study", "report", str(tmp_path)])
    assert other.exit_code == 2 and "not a study directory" in other.stderr


def test_the_ecdf_counts_failures_in_the_denominator() -> None:
    """Hand-computed: 3 runs of a stage, 2 met after 100 and 300 evaluations: the curve
    steps to 1/3 at 100 and 2/3 at 300 and never reaches 1."""
    from hcce.viz.study import ecdf_figure, study_page

    runs = [(100, True), (300, True), (5000, False)]
    data = {
        "study": "hand",
        "seeds": [1, 2, 3],
        "results": [
            {
                "seed": i + 1,
                "stage": "A",
                "met": met,
                "epochs": 10,
                "evaluations": e,
                "test": {"checks": []},
                "command": f"hcce study run hand --seed {i + 1}",
            }
            for i, (e, met) in enumerate(runs)
        ],
        "rates": {"A": {"met": 2, "runs": 3, "wilson95": list(st.wilson(2, 3))}},
    }
    (line,) = ecdf_figure(data).axes[0].lines
    assert list(line.get_xdata()) == [0, 100, 300]
    np.testing.assert_allclose(line.get_ydata(), [0, 1 / 3, 2 / 3])
    page = study_page(data)
    assert "2/3" in page and "hcce study run hand --seed 3" in page and "data:image/png" in page


def test_an_interrupted_study_says_how_the_study_goes_on(tmp_path, monkeypatch) -> None:
    # Ctrl-C inside a seed's run: the line names the study command (with the seeds and stages
    # asked for), not `hcce resume`, which would skip the study's checks.
    from hcce.experiments.runner import Interrupted

    study = _study(tmp_path, seeds=(2,), epochs=2)
    run_dir = tmp_path / "s" / "seed-2" / "q1"

    def interrupted(*args, **kwargs):
        raise Interrupted(run_dir, 1)

    monkeypatch.setattr(st, "run_study", interrupted)
    out = tmp_path / "s"
    result = CliRunner().invoke(
        app, ["study", "run", study.source, "--out", str(out), "--seed", "2", "--stage", "q1"]
    )
    assert result.exit_code == 130 and "Traceback" not in result.output
    line = " ".join(result.stderr.split())
    assert f"{run_dir} keeps its 1 complete epochs" in line
    assert f"hcce study run {study.source} --out {out} --seed 2 --stage q1" in line


def test_a_study_directory_takes_more_seeds_and_nothing_else(tmp_path, monkeypatch) -> None:
    """The same study with more seeds goes on in its directory (its copy lists them); fewer
    seeds, or any other change, is another study and is refused."""
    ran: list[int] = []
    monkeypatch.setattr(st, "run_chain", lambda study, d, seed, stages, say: ran.append(seed) or [])
    one = _study(tmp_path, seeds=(1, 2))
    st.run_study(one, tmp_path / "s", say=lambda _: None)
    lines: list[str] = []
    more = st.study_from_text(one.text.replace("seeds = [1, 2]", "seeds = [1, 2, 3]"), "m.toml")
    st.run_study(more, tmp_path / "s", say=lines.append)
    assert ran == [1, 2, 1, 2, 3]
    assert lines == [f"{tmp_path / 's'}: seeds added to the study: 3"]
    assert st.load_study_dir(tmp_path / "s").seeds == (1, 2, 3)
    fewer = st.study_from_text(one.text, "f.toml")  # seed 3 dropped from the reports: refused
    other = st.study_from_text(more.text.replace("lifetimes = ", "lifetimes = 1", 1), "o.toml")
    for study in (fewer, other):
        with pytest.raises(ExperimentError, match="holds another study"):
            st.run_study(study, tmp_path / "s", say=lambda _: None)
    assert ran == [1, 2, 1, 2, 3]
