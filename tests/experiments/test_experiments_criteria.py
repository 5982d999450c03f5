"""``hcce criteria``: the statistics against hand-computed cases and against simulated
agents whose answers are known (win-stay only succeeds in (1 - 0.5^f)^2 of lifetimes from
trial f on, docs/model.md §7; win-stay lose-shift always, and re-adapts one trial after a reversal),
the wiring of :func:`criteria` with those agents in place of the brain, then the real command
end to end on tiny champions (random genomes of the tiny stage-1 / stage-2 experiments)."""

from __future__ import annotations

import json
import operator
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiment_cases import stage_texts
from hcce import store
from hcce.brain.model import model_to_dict
from hcce.cli import app
from hcce.experiments import criteria as cr
from hcce.experiments import replay as rp
from hcce.experiments.spec import experiment_from_text
from hcce.world.protocol import ANY, LEFT, NO_CHOICE, OS, RIGHT, SS, strategy_schedule

L, R, N = LEFT, RIGHT, NO_CHOICE
runner = CliRunner()


# --- hand-computed cases ---------------------------------------------------------------------


def test_win_stay_lose_shift_by_hand() -> None:
    cue = np.array([[L, R, R, L, L, R], [L, R, L, R, L, R]])
    choice = np.array([[L, L, R, L, N, R], [R, R, R, R, L, R]])
    rewarded = choice == cue  # SS
    # lifetime 0, cue L: pairs 0 -> 3 win, stay; 3 -> 4 no choice, skipped.
    #             cue R: pairs 1 -> 2 loss, shift; 2 -> 5 win, stay.
    # lifetime 1, cue L: 0 -> 2 loss, stay (R again); 2 -> 4 loss, shift.
    #             cue R: 1 -> 3 win, stay; 3 -> 5 win, stay.
    stats = cr.win_stay_lose_shift(choice, rewarded, cue)
    assert stats == {
        "wins": 4,
        "stays": 4,
        "p_stay_after_win": 1.0,
        "losses": 3,
        "shifts": 2,
        "p_shift_after_loss": pytest.approx(2 / 3),
        "p_shift_vs_chance": pytest.approx(4 / 8),  # P(X >= 2), X ~ B(3, 1/2)
        "skipped": 1,
    }
    assert cr.learning_mode(stats) == "undetermined"  # 3 losses < min_events = 5
    few = cr.Thresholds(min_events=3)
    assert cr.learning_mode(stats, few) == "win-stay only"  # 2/3 < 0.75
    assert cr.learning_mode(stats, cr.Thresholds(min_events=3, lose_shift=0.6)) == (
        "win-stay, lose-shift"
    )


def test_readaptation_by_hand() -> None:
    tc = np.array(
        [
            [1, 1, 0, 1, 1],  # switch before trial 3: wrong once, then right: 1 trial
            [1, 1, 1, 1, 1],  # right at once: 0
            [1, 1, 0, 1, 0],  # last trial wrong: never
            [0, 0, 1, 0, 1],  # not adapted before; right from the third trial after: 2
        ],
        bool,
    )
    out = cr.readaptation(tc, 2)
    assert out["switch_trial"] == 3 and out["trials_after_switch"] == 3
    assert out["trials_to_readapt"] == [1, 0, None, 2]
    assert out["adapted_before"] == 0.75
    assert out["all"] == {
        "readapted": 0.75,
        "n": 3,
        "mean": 1.0,
        "median": 1.0,
        "histogram": {"0": 1, "1": 1, "2": 1, "never": 1},
    }
    assert out["adapted_before_switch"] == {
        "readapted": pytest.approx(2 / 3),
        "n": 2,
        "mean": 0.5,
        "median": 0.5,
        "histogram": {"0": 1, "1": 1, "2": 0, "never": 1},
    }
    for bad in (0, 5):
        with pytest.raises(ValueError, match="switch trial"):
            cr.readaptation(tc, bad)


def test_success_pairs_and_consistency_by_hand() -> None:
    tc = np.array([[0, 1, 1, 1], [1, 1, 0, 1], [0, 0, 1, 1]], bool)
    assert cr.lifetime_success(tc).tolist() == [True, False, True]
    assert cr.success_rate(tc) == pytest.approx(2 / 3)
    assert cr.success_rate(tc, from_trial=4) == 1.0
    assert cr.success_rate(tc[:, :2]) is None  # no third trial: nothing to judge
    assert cr.trial_success(tc) == pytest.approx([1 / 3, 2 / 3, 2 / 3, 1.0])
    assert cr.pairs_correct(np.array([[1, 0, 1, 1]], bool)) == 0.75
    cue, choice = np.array([[L, R, R, L]]), np.array([[L, N, L, R]])
    assert cr.consistent_fraction(choice, cue, SS) == 0.25
    assert cr.consistent_fraction(choice, cue, OS) == 0.5  # no choice is neither
    assert cr.binomial_tail(0, 7) == pytest.approx(1.0)
    assert cr.binomial_tail(3, 3) == pytest.approx(1 / 8)
    assert cr.binomial_tail(2, 4, 0.25) == pytest.approx(1 - 0.75**4 - 4 * 0.25 * 0.75**3)
    assert cr.binomial_tail(600, 1000) == pytest.approx(1.36e-10, rel=0.05)  # no overflow


def test_replay_numbers_by_hand() -> None:
    """The numbers every view of a replay shows, on 4 lifetimes of 4 trials."""
    tc = np.array([[0, 1, 1, 1], [1, 1, 1, 1], [0, 0, 1, 1], [1, 1, 0, 1]], bool)
    res = rp.Replay("os", tc, {"E_wm": np.array([0.1, 0.2, 0.3, 0.4])}, {}, None, {"b": 1})
    got = cr.replay_numbers(res)
    assert got["trial_success"] == [0.5, 0.75, 0.75, 1.0]
    assert got["lifetimes_from_third"] == 3 and got["all_trials_from_third"] == 0.75
    assert got["lifetimes"] == 4 and got["task"] == "os" and got["build"] == {"b": 1}
    assert got["measures"] == {"E_wm": pytest.approx(0.25)}
    short = cr.replay_numbers(rp.Replay("ss", tc[:, :2], {}, {}, None, {}))
    assert short["all_trials_from_third"] is None and short["lifetimes_from_third"] is None


def test_wm_comparison_and_checks_by_hand() -> None:
    random = np.arange(21) / 100  # q95 at position 0.95 * 20 = 19: 0.19
    wm = cr.wm_comparison(np.array([0.1, 0.3]), random)
    assert wm["random_quantile"] == pytest.approx(0.19)
    assert wm["champion_mean"] == pytest.approx(0.2)
    assert wm["random_below_champion"] == pytest.approx(20 / 21)
    assert cr.check("pairs_correct", 0.95, ">=", 0.95, 1)["passed"] is True
    assert cr.check("pairs_correct", 0.949, ">=", 0.95, 1)["passed"] is False
    assert cr.check("lesion_os_success", 0.2, "<=", 0.1, 1)["kind"] == "control"
    assert cr.check("os_success", None, ">=", 0.9, 1)["passed"] is None
    ok, bad, unknown = ({"kind": "criterion", "passed": p} for p in (True, False, None))
    assert cr.all_pass([ok, ok], "criterion") is True
    assert cr.all_pass([ok, unknown, bad], "criterion") is False
    assert cr.all_pass([ok, unknown], "criterion") is None
    assert cr.all_pass([ok], "control") is None


def test_task_specs() -> None:
    assert cr.parse_task("os") == "os"
    assert cr.parse_task("os:2, SS:1") == ["os", "os", "ss"]
    for bad in ("os:x", "os:0", "foo:2", "os:2,ss"):
        with pytest.raises(ValueError, match="STRATEGY:PAIRS"):
            cr.parse_task(bad)
    assert cr.reversal_spec(OS, SS, 6) == "os:6,ss:6"
    assert cr.reversal_spec(SS, OS, 3) == "ss:2,os:4"
    assert cr.check_seed(0, "os") != cr.check_seed(0, "ss") != cr.check_seed(1, "ss")
    assert cr.check_seed(5, "os") == cr.check_seed(5, "os")


# --- simulated agents ------------------------------------------------------------------------


def simulate(schedule, lifetimes: int, rng, mode: str = "wsls"):
    """Per-pair outcome of an agent holding one arm per cue, started at random: ``wsls`` keeps
    a rewarded arm and switches after a loss, ``ws`` keeps a rewarded arm and draws again at
    random after a loss, ``fixed`` always answers SS (it never learns)."""
    schedule = np.asarray(schedule)
    n, k, rows = schedule.size, lifetimes, np.arange(lifetimes)
    first_right = rng.random((k, n // 2)) < 0.5
    cue = np.stack([first_right, ~first_right], -1).reshape(k, n).astype(int)
    arm = rng.integers(0, 2, (k, 2))
    choice, rewarded = np.zeros((k, n), int), np.zeros((k, n), bool)
    for p in range(n):
        c = cue[:, p]
        a = c if mode == "fixed" else arm[rows, c]
        r = (schedule[p] == ANY) | (a == np.where(schedule[p] == SS, c, 1 - c))  # any: both arms
        choice[:, p], rewarded[:, p] = a, r
        again = 1 - a if mode == "wsls" else rng.integers(0, 2, k)
        arm[rows, c] = np.where(r, a, again)
    return rewarded.reshape(k, n // 2, 2).all(-1), choice, rewarded, cue


def test_win_stay_only_succeeds_far_less_often_than_lose_shift() -> None:
    """Win-stay with a random draw after a loss finds a cue's arm by trial f with probability
    1 - 0.5^f, so success from trial f on is (1 - 0.5^f)^2: docs/model.md §7's 56% for f = 2, about
    77% for the criterion's f = 3. Win-stay lose-shift is right from the second trial on."""
    rng = np.random.default_rng(7)
    for strategy in (OS, SS):
        schedule = np.full(12, strategy)
        tc, choice, rewarded, cue = simulate(schedule, 4000, rng, "ws")
        for f in (2, 3):  # 4 sigma of 4000 lifetimes is about 0.03
            assert cr.success_rate(tc, f) == pytest.approx((1 - 0.5**f) ** 2, abs=0.03)
        stats = cr.win_stay_lose_shift(choice, rewarded, cue)
        assert stats["p_stay_after_win"] == 1.0
        assert stats["p_shift_after_loss"] == pytest.approx(0.5, abs=0.03)
        assert cr.learning_mode(stats) == "win-stay only"
        tc, choice, rewarded, cue = simulate(schedule, 400, rng, "wsls")
        assert cr.success_rate(tc) == 1.0 and tc[:, 1:].all()
        stats = cr.win_stay_lose_shift(choice, rewarded, cue)
        assert stats["p_shift_after_loss"] == 1.0 and stats["p_shift_vs_chance"] < 1e-6
        assert cr.learning_mode(stats) == "win-stay, lose-shift"


def _fake_replay(champion, task, lifetimes, seed, lesion=(), backend="auto", trace=True):
    """rp.replay with the brain replaced by a simulated agent: win-stay lose-shift, or the fixed
    SS answer when its reward agent is silenced or it is a stage-1 model."""
    schedule = strategy_schedule(task, champion.experiment.world)
    stage_1 = not champion.experiment.measures.get("reward")
    mode = "fixed" if lesion or stage_1 else "wsls"
    tc, choice, rewarded, cue = simulate(schedule, lifetimes, np.random.default_rng(seed), mode)
    pairs = {"pair_choice": choice, "pair_rewarded": rewarded, "pair_cue_side": cue}
    return rp.Replay(str(task), tc, {"E_wm": np.full(lifetimes, 0.3)}, pairs, None, {})


def _champion(text: str, source: str) -> rp.Champion:
    exp = experiment_from_text(text, source)
    genomes = {n: np.zeros(k) for n, k in exp.model.genome_lengths().items()}
    return rp.champion_of(exp, genomes, source)


def test_criteria_wiring_with_simulated_agents(monkeypatch) -> None:
    monkeypatch.setattr(rp, "replay", _fake_replay)
    monkeypatch.setattr(cr, "random_wm", lambda *a: np.arange(21) / 100)
    s1, s2 = stage_texts("f", trials=6, pattern_measures=True)
    one, two = _champion(s1, "f1"), _champion(s2, "f2")
    out = cr.criteria(two, "auto", lifetimes=40, seed=3, control=one)
    json.dumps(out)  # plain numbers only
    checks = {c["name"]: c for c in out["checks"]}
    assert out["stage"] == 2 and out["passed"] is True and out["controls_as_expected"] is True
    assert checks["os_success"]["value"] == 1.0 and checks["ss_success"]["value"] == 1.0
    assert checks["lesion_os_success"]["value"] == 0.0  # SS answers under OS rewards
    assert checks["inborn_kept"]["value"] == 1.0
    assert out["lesion"]["agent"] == "B" and out["lesion"]["ss"]["success"] == 1.0
    for task in ("os", "ss"):
        assert out["learning"][task]["mode"] == "win-stay, lose-shift"
        assert out["learning"][task]["trial_success"][1:] == [1.0] * 5
    for label, spec in (("os>ss", "os:6,ss:6"), ("ss>os", "ss:6,os:6")):
        rev = out["reversal"][label]
        assert rev["task"] == spec and rev["switch_trial"] == 4
        assert rev["adapted_before"] == 1.0
        assert rev["trials_to_readapt"] == [1] * 40  # both pairs wrong once, then shifted
        assert rev["trial_success"][3] == 0.0
    seeds = [c["seed"] for c in out["checks"]]
    assert len(set(seeds)) == len(seeds)  # fresh lifetimes per check
    first = cr.criteria(one, "auto", lifetimes=40, seed=3)
    checks = {c["name"]: c for c in first["checks"]}
    assert first["stage"] == 1 and set(checks) == {"pairs_correct", "wm_above_random",
                                                    "drives_without_wm", "inborn_kept"}  # fmt: skip
    # the simulated stage-1 agent answers SS whatever is silenced: every pair ends in an arm
    assert checks["drives_without_wm"]["kind"] == "control"
    assert checks["drives_without_wm"]["value"] == 1.0 and checks["drives_without_wm"]["passed"]
    assert first["wm_silenced"]["lesion"] == [first["wm_silenced"]["agent"]]
    assert first["wm_silenced"]["task"] == "any"
    # a study asks for the criterion alone, or with the control it requires
    plain = cr.success_checks(one, 1, 40, 3)
    assert [c["name"] for c in plain] == ["pairs_correct", "wm_above_random"]
    required = cr.success_checks(one, 1, 40, 3, require=("drives_without_wm",))
    assert [c["name"] for c in required][-1] == "drives_without_wm"
    # a study's bound on the champion's mean E_wm (0.3 here): one more criterion, after the rest
    for bound, passed in ((0.29, True), (0.31, False)):
        bounded = cr.success_checks(one, 1, 40, 3, thresholds=cr.Thresholds(wm_at_least=bound))
        assert [c["name"] for c in bounded] == ["pairs_correct", "wm_above_random", "wm_at_least"]
        assert bounded[-1]["value"] == pytest.approx(0.3) and bounded[-1]["passed"] is passed
    with pytest.raises(ValueError, match="cannot require 'inborn_kept'"):
        cr.success_checks(one, 1, 40, 3, require=("inborn_kept",))
    assert checks["pairs_correct"]["value"] == 1.0 and checks["pairs_correct"]["passed"]
    assert checks["wm_above_random"]["threshold"] == pytest.approx(0.19)  # 0.3 > q95
    assert checks["wm_above_random"]["passed"] is True
    assert first["control"]["pairs_correct"] == 0.0 and first["control"]["inborn"] == "ss"
    with pytest.raises(ValueError, match="not a stage-1 champion"):
        cr.criteria(two, "1")
    with pytest.raises(ValueError, match="no reward agent"):
        cr.criteria(one, "2")
    with pytest.raises(ValueError, match="control"):
        cr.criteria(two, control=two)


# --- the command, end to end on tiny champions -----------------------------------------------


@pytest.fixture(scope="module")
def champions(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("criteria")
    rng = np.random.default_rng(11)
    out = {}
    for name, text in zip(("t1", "t2"), stage_texts("t", 3, True), strict=True):
        exp = experiment_from_text(text, name)
        genomes = {n: rng.uniform(size=k) for n, k in exp.model.genome_lengths().items()}
        out[name] = store.save_champion(root / f"{name}.npz", genomes, model_to_dict(exp.model),
                                        seed=0, experiment=name,
                                        meta={"experiment_text": text})  # fmt: skip
    return out


def _json(args: list[str]) -> dict:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return json.loads(result.output.strip().splitlines()[-1])


def test_cli_criteria_stage_2_with_control(champions, tmp_path: Path) -> None:
    md = tmp_path / "criteria.md"
    args = ["--lifetimes", "3", "--seed", "2", "--brain", "jax", "--json", "--markdown", str(md)]
    out = _json(["criteria", str(champions["t2"]), "--control", str(champions["t1"]), *args])
    assert out["stage"] == 2 and out["trials"] == 3 and out["lifetimes"] == 3
    names = [c["name"] for c in out["checks"]]
    assert names == ["os_success", "ss_success", "lesion_os_success", "inborn_kept"]
    ops = {">=": operator.ge, "<=": operator.le}
    for c in out["checks"]:
        assert c["passed"] == ops[c["op"]](c["value"], c["threshold"])
    # Each number is reproducible by a plain replay with the recorded seed.
    champ = rp.load(str(champions["t2"]))
    again = rp.replay(champ, "os", 3, out["checks"][0]["seed"], (), "jax", trace=False)
    assert cr.success_rate(again.trial_correct) == out["checks"][0]["value"]
    assert cr.trial_success(again.trial_correct) == out["learning"]["os"]["trial_success"]
    assert out["reversal"]["os>ss"]["task"] == "os:2,ss:4"
    text = md.read_text()
    assert "| os_success | criterion |" in text and "## Reversal within one lifetime" in text


def test_cli_criteria_on_fewer_trials_is_the_lifetimes_start(champions) -> None:
    # --trials 2 judges the T = 3 champion on two-trial lifetimes, which are the first two
    # trials of its own (a lifetime is causal: same keys, same steps).
    out = _json(["criteria", str(champions["t2"]), "--lifetimes", "3", "--seed", "2",
                 "--brain", "jax", "--json", "--trials", "2"])  # fmt: skip
    assert out["trials"] == 2 and out["reversal"]["os>ss"]["task"] == "os:2,ss:2"
    champ = rp.load(str(champions["t2"]))
    seed = out["checks"][0]["seed"]
    short = rp.replay(rp.with_trials(champ, 2), "os", 3, seed, (), "jax", trace=False)
    full = rp.replay(champ, "os", 3, seed, (), "jax", trace=False)
    assert short.trial_correct.shape[-1] == 2
    np.testing.assert_array_equal(short.trial_correct, full.trial_correct[..., :2])
    assert cr.success_rate(short.trial_correct) == out["checks"][0]["value"]


def test_cli_criteria_stage_1_rich(champions) -> None:
    result = runner.invoke(app, ["criteria", str(champions["t1"]), "--lifetimes", "3",
                                 "--brain", "jax"])  # fmt: skip
    assert result.exit_code == 0, result.output
    for needle in ("pairs_correct", "wm_above_random", "inborn_kept", "Working memory"):
        assert needle in result.output
    strict = runner.invoke(app, ["criteria", str(champions["t1"]), "--lifetimes", "3",
                                 "--brain", "jax", "--strict"])  # fmt: skip
    assert strict.exit_code == 1  # random genomes fail the criteria


def test_random_assemblies_differ(champions) -> None:
    champ = rp.load(str(champions["t1"]))
    wm = cr.random_wm(champ, SS, 8, 5, "jax")
    assert wm.shape == (8,) and np.all((wm >= 0) & (wm <= 1)) and len(set(wm.tolist())) > 2
    assert np.array_equal(cr.random_wm(champ, SS, 8, 5, "jax"), wm)
    assert not np.array_equal(cr.random_wm(champ, SS, 8, 6, "jax"), wm)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["criteria", "no-such-champion"], "no champion file"),
        (["criteria", "T1", "--stage", "2"], "no reward agent"),
        (["criteria", "T2", "--stage", "1"], "not a stage-1 champion"),
        (["criteria", "T2", "--control", "T2"], "control"),
        (["criteria", "T1", "--stage", "3"], "choose 1, 2 or auto"),
        (["replay", "T2", "--task", "os:2,ss:3"], "one entry per pair"),
        (["replay", "T2", "--task", "os:two"], "STRATEGY:PAIRS"),
    ],
)
def test_bad_input_is_one_line(champions, args: list[str], needle: str) -> None:
    args = [str(champions[a.lower()]) if a in ("T1", "T2") else a for a in args]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output


def test_cli_replay_reversal_task(champions) -> None:
    out = _json(["replay", str(champions["t2"]), "--task", "ss:2,os:4", "--lifetimes", "2",
                 "--brain", "jax", "--json"])  # fmt: skip
    assert out["task"] == "ss:2,os:4" and len(out["trial_success"]) == 3
