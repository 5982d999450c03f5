"""``hcce study compare``: two studies paired seed by seed, checked against hand-computed
splits, best-so-far values, Wilson intervals and exact sign-test p-values, on study
directories written by hand (results, checks and metrics as a study run leaves them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hcce.cli import app
from hcce.experiments import study as st
from hcce.experiments.study_compare import compare, sign_test
from hcce.store.metrics import Metrics

STAGE = "redesign-pm-t12"


def _study_dir(root: Path, name: str, seeds, runs: dict) -> Path:
    """A study directory: study.toml, and per seed its stage's result (``met``: True/False,
    None while running), checks (epoch -> OS value) and best score per epoch."""
    d = root / name
    d.mkdir()
    (d / "study.toml").write_text(
        f'format_version = 1\nname = "{name}"\nseeds = {list(seeds)}\n'
        f'[[stage]]\nname = "{STAGE}"\nexperiment = "{STAGE}"\ncriterion = 2\nepochs = 70\n'
    )
    for seed, (met, checks, scores) in runs.items():
        base = d / f"seed-{seed}"
        (base / STAGE).mkdir(parents=True)
        with Metrics(base / STAGE / "metrics.sqlite") as metrics:
            for epoch, score in enumerate(scores):
                metrics.append(epoch, {}, best_score=score)
        (base / f"{STAGE}.checks.json").write_text(json.dumps({
            str(e): {"met": False, "checks": [{"name": "os_success", "value": v}]}
            for e, v in checks.items()
        }))  # fmt: skip
        if met is not None:
            (base / f"{STAGE}.json").write_text(json.dumps({"met": met, "gave_up_at": None}))
    return d


def _pair(root: Path) -> tuple[Path, Path]:
    # seeds 1-3 in both; 4 only in A, 5 only in B (left out)
    a = _study_dir(root, "a", [1, 2, 3, 4], {
        1: (True, {10: 0.9, 20: 0.95}, [0.1, 0.05, 0.3]),
        2: (False, {10: 0.0}, [0.0, 0.4]),
        3: (None, {}, [0.5]),  # still running
        4: (True, {}, [0.9]),
    })  # fmt: skip
    b = _study_dir(root, "b", [1, 2, 3, 5], {
        1: (False, {10: 0.2}, [0.2, 0.1]),
        2: (False, {10: 0.1}, [0.4, 0.0]),
        3: (True, {}, [0.1, 0.2, 0.3]),
        5: (True, {}, [1.0]),
    })  # fmt: skip
    return a, b


def test_sign_test_matches_the_binomial_by_hand() -> None:
    assert sign_test(0, 6) == pytest.approx(2 / 64)  # 2 * P(X <= 0), n = 6
    assert sign_test(9, 1) == pytest.approx(2 * (1 + 10) / 1024)
    assert sign_test(5, 5) == 1.0 and sign_test(0, 0) == 1.0
    assert sign_test(3, 4) == sign_test(4, 3)


def test_pairs_by_seed_and_the_three_comparisons(tmp_path) -> None:
    a, b = _pair(tmp_path)
    got = compare(st.load_study_dir(a), a, st.load_study_dir(b), b)
    assert got["seeds"] == [1, 2, 3]
    stage = got["stages"][STAGE]
    pairs = {p["seed"]: p for p in stage["pairs"]}
    # best so far at the last epoch both reached: seed 1 at epoch 1 (A 0.1 after 0.1, 0.05;
    # B 0.2), seed 2 at 1 (0.4 each), seed 3 at 0 (A 0.5, B 0.1)
    assert (pairs[1]["common_epoch"], pairs[1]["best_a"], pairs[1]["best_b"]) == (1, 0.1, 0.2)
    assert (pairs[2]["best_a"], pairs[2]["best_b"]) == (0.4, 0.4)
    assert (pairs[3]["common_epoch"], pairs[3]["best_a"], pairs[3]["best_b"]) == (0, 0.5, 0.1)
    assert stage["progress"] == {"a": 1, "b": 1, "equal": 1, "sign_test_p": 1.0}
    # ended on both: seeds 1 (A only) and 2 (neither); seed 3 is still running on A
    assert pairs[3]["outcome_a"] == "running" and pairs[3]["outcome_b"] == "yes"
    assert stage["success"] == {
        "both": 0, "a_only": 1, "b_only": 0, "neither": 1, "sign_test_p": 1.0,
    }  # fmt: skip
    # rates over each side's ended pairs: A 1 of 2, B 1 of 3 (seed 4, 5 unpaired: left out)
    assert stage["rates"]["a"] == {"met": 1, "runs": 2, "wilson95": list(st.wilson(1, 2))}
    assert stage["rates"]["b"] == {"met": 1, "runs": 3, "wilson95": list(st.wilson(1, 3))}
    # checks both sides ran at the same epoch only
    assert pairs[1]["checks"] == {10: {"a": {"os_success": 0.9}, "b": {"os_success": 0.2}}}
    assert pairs[3]["checks"] == {}


def test_cli_compare_json_table_and_bad_input(tmp_path) -> None:
    a, b = _pair(tmp_path)
    out = CliRunner().invoke(app, ["study", "compare", str(a), str(b), "--json"])
    assert out.exit_code == 0, out.output
    data = json.loads(out.output)
    assert data["stages"][STAGE]["success"]["a_only"] == 1
    table = CliRunner().invoke(app, ["study", "compare", str(a), str(b)])
    assert table.exit_code == 0 and "only A 1" in table.output and "A higher 1" in table.output
    # not a study directory; no seed in common: one line each, exit 2
    lone = _study_dir(tmp_path, "lone", [9], {})
    for args in ([str(a), str(tmp_path)], [str(a), str(lone)]):
        bad = CliRunner().invoke(app, ["study", "compare", *args])
        assert bad.exit_code == 2 and "Traceback" not in bad.output
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_a_damaged_result_is_named_by_report_and_compare(tmp_path) -> None:
    a, b = _pair(tmp_path)
    (a / "seed-1" / f"{STAGE}.json").write_text('{"met": tru')  # cut short
    for args in (["compare", str(a), str(b)], ["report", str(a)]):
        bad = CliRunner().invoke(app, ["study", *args])
        assert bad.exit_code == 2 and "Traceback" not in bad.output
        assert "damaged study file" in bad.stderr and f"seed-1/{STAGE}.json" in bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
