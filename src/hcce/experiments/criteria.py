"""The acceptance numbers for a champion (model.md §5, §7; docs/criteria.md), as plain dicts.

- stage 1 (an inborn SS or OS strategy): fraction of pairs correct over fresh lifetimes, and its
  E_wm (eq. 4) against random assemblies of the same model;
- stage 2 (a redesign with a reward agent, VTA): under OS and under SS rewards, the fraction of
  fresh lifetimes correct in every trial from the third on (the paper's Figs. 5–6);
- controls: a stage-1 champion under the other strategy's rewards keeps its inborn answer; the
  redesign with its reward agent silenced fails to learn OS;
- how it learns: per-trial success curves, win-stay / lose-shift, reversals in one lifetime.

The statistics are pure functions of the per-pair outcome arrays a replay yields
(``trial_correct [K, T]``, ``pair_choice``, ``pair_rewarded``, ``pair_cue_side [K, 2T]``).
Each check runs its own fresh lifetimes through :func:`hcce.experiments.replay.replay`, with a
replay seed derived from ``(seed, check name)`` and recorded in the result, so
``hcce replay CHAMPION --task TASK --lifetimes K --seed SEED`` reproduces any one of them.
"""

from __future__ import annotations

import contextvars
import dataclasses
import itertools
import math
import operator
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hcce.brain.backend import resolve_backend
from hcce.brain.build_class import build_class
from hcce.experiments import replay as rp
from hcce.experiments.spec import Experiment, ExperimentError
from hcce.world.protocol import LEFT, OS, RIGHT, SS, STRATEGIES

NAMES = {SS: "ss", OS: "os"}
OPS: dict[str, Callable[[float, float], bool]] = {
    ">=": operator.ge,
    ">": operator.gt,
    "<=": operator.le,
}


@dataclass(frozen=True)
class Thresholds:
    """The stage criteria's thresholds (the paper's success criterion, ours for stage 1) and
    the ones we chose for the controls and the learning mode."""

    pairs_correct: float = 0.95  # stage 1: fraction of pairs correct, inborn strategy
    wm_quantile: float = 0.95  # stage 1: champion's mean E_wm above this quantile of random
    # stage 1, where a study asks (0: not asked): the champion's mean E_wm at least this, so
    # that stage 2 builds on memory it can use, not on memory barely above random assemblies'
    wm_at_least: float = 0.0
    success: float = 0.90  # stage 2: lifetimes correct from trial `from_trial` on, OS and SS
    inborn_kept: float = 0.90  # control: stage 1 under the other rewards keeps its answer
    lesion_success: float = 0.10  # control: reward agent silenced, OS success at most this
    drives_without_wm: float = 0.90  # control: wm agent silenced, pairs still end in an arm
    win_stay: float = 0.75  # learning mode: P(stay | win) at least this is "win-stay"
    lose_shift: float = 0.75  # learning mode: P(shift | loss) at least this is "lose-shift"
    min_events: int = 5  # fewer wins or losses than this: the mode is "undetermined"
    from_trial: int = 3  # success: every trial from this one (1-based) on is correct


# --- statistics over per-pair outcomes (pure, numpy) -----------------------------------------


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if np.size(x) else None


def trial_success(trial_correct: np.ndarray) -> list[float]:
    """Per trial, the fraction of lifetimes in which it was correct (both pairs)."""
    return [float(x) for x in np.asarray(trial_correct, bool).mean(0)]


def lifetime_success(trial_correct: np.ndarray, from_trial: int = 3) -> np.ndarray | None:
    """Per lifetime, whether every trial from ``from_trial`` (1-based) on is correct; None when
    the lifetime has fewer trials (nothing to judge)."""
    tc = np.asarray(trial_correct, bool)
    if tc.shape[1] < from_trial:
        return None
    return tc[:, from_trial - 1 :].all(1)


def success_rate(trial_correct: np.ndarray, from_trial: int = 3) -> float | None:
    ok = lifetime_success(trial_correct, from_trial)
    return None if ok is None else float(ok.mean())


def replay_numbers(result) -> dict:
    """What every view of a replay shows (``hcce replay`` and its ``--json``, the demo, the
    report), computed once from a :class:`~hcce.experiments.replay.Replay`: per-trial success,
    the lifetimes correct in every trial from the third on (count, rate; None under three
    trials), the measures' means over lifetimes and the build class it ran on."""
    later = lifetime_success(result.trial_correct, from_trial=3)
    return {
        "task": result.task,
        "lifetimes": int(np.asarray(result.trial_correct).shape[0]),
        "trial_success": trial_success(result.trial_correct),
        "all_trials_from_third": None if later is None else float(later.mean()),
        "lifetimes_from_third": None if later is None else int(later.sum()),
        "measures": {m: float(np.mean(v)) for m, v in result.measures.items()},
        "build": result.build,
    }


def pairs_correct(pair_rewarded: np.ndarray) -> float:
    """The fraction of all pairs of all lifetimes that ended in the correct arm."""
    return float(np.asarray(pair_rewarded, bool).mean())


def strategy_arm(strategy: int, cue_side: np.ndarray) -> np.ndarray:
    """The arm a strategy answers for a cue: the cue's side (SS) or the other one (OS)."""
    cue = np.asarray(cue_side)
    return cue if strategy == SS else 1 - cue


def consistent_fraction(pair_choice: np.ndarray, pair_cue_side: np.ndarray, strategy: int) -> float:
    """The fraction of pairs whose choice is the one ``strategy`` gives for the pair's cue
    (a pair without a choice is not consistent), whatever the rewards were."""
    return float((np.asarray(pair_choice) == strategy_arm(strategy, pair_cue_side)).mean())


def binomial_tail(k: int, n: int, p: float = 0.5) -> float:
    """P(X >= k) for X ~ Binomial(n, p), 0 < p < 1 (in log space: n may be large)."""
    lg = math.lgamma
    logs = [lg(n + 1) - lg(i + 1) - lg(n - i + 1) + i * math.log(p) + (n - i) * math.log1p(-p)
            for i in range(max(k, 0), n + 1)]  # fmt: skip
    return min(1.0, math.fsum(math.exp(x) for x in logs))


def win_stay_lose_shift(
    pair_choice: np.ndarray, pair_rewarded: np.ndarray, pair_cue_side: np.ndarray
) -> dict:
    """Win-stay / lose-shift per cue: each pair against the previous trial's pair with the same
    cue (the association cue -> arm, the one docs/model.md §7's 56% remark is about).

    A *win* is a previous pair that ended in the rewarded arm, a *loss* one that ended in the
    other arm; *stay* = the same arm again, *shift* = the other arm. Transitions where either
    pair made no choice are left out (``skipped``). ``p_shift_vs_chance`` is P(at least this
    many shifts | losses) if a loss were followed by a coin flip (random exploration).
    """
    choice = np.asarray(pair_choice)
    rewarded = np.asarray(pair_rewarded, bool)
    cue = np.asarray(pair_cue_side)
    wins = stays = losses = shifts = skipped = 0
    for k in range(choice.shape[0]):
        for side in (LEFT, RIGHT):
            idx = np.flatnonzero(cue[k] == side)
            for prev, nxt in itertools.pairwise(idx):
                a, b = choice[k, prev], choice[k, nxt]
                if a not in (LEFT, RIGHT) or b not in (LEFT, RIGHT):
                    skipped += 1
                elif rewarded[k, prev]:
                    wins += 1
                    stays += int(a == b)
                else:
                    losses += 1
                    shifts += int(a != b)
    return {
        "wins": wins,
        "stays": stays,
        "p_stay_after_win": stays / wins if wins else None,
        "losses": losses,
        "shifts": shifts,
        "p_shift_after_loss": shifts / losses if losses else None,
        "p_shift_vs_chance": binomial_tail(shifts, losses) if losses else None,
        "skipped": skipped,
    }


def learning_mode(stats: dict, thresholds: Thresholds = Thresholds()) -> str:
    """``win-stay, lose-shift`` / ``win-stay only`` / ``lose-shift only`` / ``neither``, or
    ``undetermined`` with fewer than ``min_events`` wins or losses."""
    if min(stats["wins"], stats["losses"]) < thresholds.min_events:
        return "undetermined"
    stay = stats["p_stay_after_win"] >= thresholds.win_stay
    shift = stats["p_shift_after_loss"] >= thresholds.lose_shift
    return {
        (True, True): "win-stay, lose-shift",
        (True, False): "win-stay only",
        (False, True): "lose-shift only",
        (False, False): "neither",
    }[(stay, shift)]


def _stats(values: Sequence[int]) -> dict:
    v = np.asarray(values, float)
    return {
        "n": int(v.size),
        "mean": float(v.mean()) if v.size else None,
        "median": float(np.median(v)) if v.size else None,
    }


def readaptation(trial_correct: np.ndarray, switch_trial: int) -> dict:
    """Re-adaptation after a strategy switch at trial index ``switch_trial`` (0-based: the
    first trial under the new strategy).

    Per lifetime, ``trials_to_readapt`` = the number of trials after the switch before the
    first trial from which every later trial of the lifetime is correct: 0 = correct from the
    first trial under the new strategy on, None = its last trial is wrong (never re-adapted).
    ``adapted_before``: the last trial before the switch was correct. Statistics are given over
    all lifetimes and over those adapted before the switch (a reversal in the strict sense).
    """
    tc = np.asarray(trial_correct, bool)
    if not 1 <= switch_trial < tc.shape[1]:
        raise ExperimentError(f"switch trial {switch_trial} must be in [1, T = {tc.shape[1]})")
    post = tc[:, switch_trial:]
    suffix = np.flip(np.logical_and.accumulate(np.flip(post, 1), 1), 1)  # all(post[:, j:])
    done = suffix[:, -1]
    first = np.argmax(suffix, 1)
    per = [int(first[k]) if done[k] else None for k in range(tc.shape[0])]
    before = tc[:, switch_trial - 1]

    def block(rows: np.ndarray) -> dict:
        got = [per[k] for k in np.flatnonzero(rows) if per[k] is not None]
        out = {"readapted": _mean(done[rows]), **_stats(got)}
        out["histogram"] = {str(j): got.count(j) for j in range(post.shape[1])}
        out["histogram"]["never"] = int(rows.sum()) - len(got)
        return out

    return {
        "switch_trial": switch_trial + 1,  # 1-based, as in the tables
        "trials_after_switch": post.shape[1],
        "adapted_before": _mean(before),
        "trials_to_readapt": per,
        "all": block(np.ones(tc.shape[0], bool)),
        "adapted_before_switch": block(before),
    }


def wm_comparison(champion: np.ndarray, random: np.ndarray, quantile: float = 0.95) -> dict:
    """The champion's E_wm over its lifetimes against the E_wm of random assemblies."""
    c, r = np.asarray(champion, float), np.asarray(random, float)
    mean = float(c.mean())
    return {
        "champion_mean": mean,
        "champion_median": float(np.median(c)),
        "random_mean": float(r.mean()),
        "random_median": float(np.median(r)),
        "random_quantile": float(np.quantile(r, quantile)),
        "quantile": quantile,
        "random_below_champion": float((r < mean).mean()),
        "random_assemblies": int(r.size),
    }


# What each check measures (docs/criteria.md); controls pass when they behave as expected.
WHAT = {
    "pairs_reach_an_arm": "pairs that end in an arm, `any` rewards (both arms correct)",
    "pairs_correct": "pairs correct under the inborn strategy's rewards",
    "wm_above_random": "mean E_wm above that quantile of random assemblies' E_wm",
    "wm_at_least": "mean E_wm at least this (a study's bound)",
    "os_success": "lifetimes correct in every trial from the third on, OS rewards",
    "ss_success": "lifetimes correct in every trial from the third on, SS rewards",
    "inborn_kept": "stage-1 champion under the other rewards: pairs given the inborn answer",
    "lesion_os_success": "reward agent (VTA) silenced: lifetimes correct from the third on, OS",
    "drives_without_wm": "working-memory agent silenced: pairs that end in an arm, `any` rewards",
}
CONTROLS = ("inborn_kept", "lesion_os_success", "drives_without_wm")
# Controls a study may require of a stage besides its criterion (stage -> names).
REQUIRABLE = {1: ("drives_without_wm",)}


def check(name: str, value: float | None, op: str, threshold: float, seed: int | None) -> dict:
    """One criterion or control (:data:`CONTROLS`) with its threshold and pass/fail (None when
    the value could not be computed); ``seed`` is the replay seed of its lifetimes."""
    passed = None if value is None else bool(OPS[op](value, threshold))
    kind = "control" if name in CONTROLS else "criterion"
    return dict(name=name, kind=kind, value=value, op=op, threshold=threshold, passed=passed,
                what=WHAT[name], seed=seed)  # fmt: skip


def all_pass(checks: Sequence[dict], kind: str) -> bool | None:
    """True if every check of ``kind`` passed, False if one failed, None if one is unknown
    (and none failed) or there is none."""
    marks = [c["passed"] for c in checks if c["kind"] == kind]
    if not marks or False in marks:
        return None if not marks else False
    return None if None in marks else True


# --- task specs ------------------------------------------------------------------------------


def parse_task(spec: str) -> str | list[str]:
    """``ss`` / ``os`` / ``any``, or one strategy per pair written as ``STRATEGY:PAIRS,...``
    (a reversal ``os:6,ss:6`` = 6 OS pairs then 6 SS pairs)."""
    spec = spec.strip()
    if ":" not in spec and "," not in spec:
        return spec
    out: list[str] = []
    for part in spec.split(","):
        name, sep, count = part.strip().partition(":")
        if not sep or name.lower() not in STRATEGIES or not count.isdigit() or int(count) < 1:
            raise ExperimentError(
                f"task {spec!r}: expected a strategy (ss, os, any) or STRATEGY:PAIRS,... "
                "such as os:6,ss:6"
            )
        out += [name.lower()] * int(count)
    return out


def reversal_spec(first: int, second: int, trials: int) -> str:
    """``first`` for the first ``trials // 2`` trials' pairs, then ``second`` (a task spec)."""
    half = trials // 2
    return f"{NAMES[first]}:{2 * half},{NAMES[second]}:{2 * (trials - half)}"


# --- stages ----------------------------------------------------------------------------------


def check_seed(seed: int, name: str) -> int:
    """The replay seed of one check: distinct per (seed, check name), stable across versions."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ExperimentError(f"seed must be an integer >= 0, got {seed!r}")
    return int(np.random.SeedSequence([seed, zlib.crc32(name.encode())]).generate_state(1)[0])


def detect_stage(exp: Experiment) -> int:
    """Stage 2 when the experiment names a reward agent (``[measures] reward``, VTA in the
    shipped redesign): it is the one that learns from reward. Else stage 1."""
    return 2 if exp.measures.get("reward") else 1


def inborn_strategy(champion: rp.Champion, flag: str = "stage 1") -> int:
    """The one fixed SS or OS strategy a stage-1 experiment evolved under; an error otherwise."""
    exp = champion.experiment
    ids = {int(s) for schedule in exp.tasks.values() for s in schedule}
    if len(ids) != 1 or next(iter(ids)) not in NAMES:
        used = " and ".join(sorted(NAMES.get(i, "any") for i in ids))
        raise ExperimentError(
            f"{flag}: {champion.source} is not a stage-1 champion: it was evolved under {used} "
            "rewards, not one inborn strategy (ss or os)"
        )
    if not exp.measures.get("wm"):
        raise ExperimentError(
            f"{flag}: {champion.source} has no working-memory agent (measures.wm of its "
            "experiment), so E_wm cannot be measured"
        )
    return ids.pop()


# Who hears "now running check X": set by criteria(on_progress=...) for the checks it runs, so
# the long silent minutes of a criteria call become one line per check, without threading a
# callback through every check function.
_PROGRESS: contextvars.ContextVar[Callable[[str], None] | None] = contextvars.ContextVar(
    "criteria_progress", default=None
)


def _say(text: str) -> None:
    hook = _PROGRESS.get()
    if hook is not None:
        hook(text)


def _run(champ, name, task, lifetimes, seed, backend, th, lesion=()) -> tuple[rp.Replay, dict]:
    lesioned = f", {', '.join(lesion)} silenced" if lesion else ""
    _say(f"{name}: {lifetimes} lifetimes under {task} rewards{lesioned}")
    s = check_seed(seed, name)
    res = rp.replay(champ, parse_task(task), lifetimes, s, lesion, backend, trace=False)
    summary = {
        "task": task,
        "lesion": list(lesion),
        "seed": s,
        "trial_success": trial_success(res.trial_correct),
        "pairs_correct": pairs_correct(res.pairs["pair_rewarded"]),
        "success": success_rate(res.trial_correct, th.from_trial),
        "measures": {m: float(v.mean()) for m, v in res.measures.items()},
    }
    return res, summary


def random_wm(
    champion: rp.Champion, strategy: int, n: int, seed: int, backend: str = "auto"
) -> np.ndarray:
    """E_wm of ``n`` random assemblies of the champion's model (every gene uniform in [0, 1),
    as evolution starts), one lifetime each under ``strategy`` (common random numbers)."""
    from hcce.brain.backend import resolve_backend
    from hcce.coevo.keys import replay_key
    from hcce.experiments.evaluator import Evaluator

    _say(f"wm_above_random: {n} random assemblies")
    exp = champion.experiment
    one = dataclasses.replace(exp, tasks={"t": (strategy,) * exp.world.n_pairs})
    rng = np.random.default_rng(seed)
    batch = {k: rng.random((n, d)) for k, d in exp.model.genome_lengths().items()}
    key = replay_key(seed)  # the replay branch of the key tree, as hcce replay's lifetimes
    return Evaluator(one, resolve_backend(backend)).run(batch, key)["t"]["E_wm"][0]


def inborn_control(champion, lifetimes, seed, backend="auto", th=Thresholds()) -> dict:
    """A stage-1 champion under the other strategy's rewards: it should keep its inborn answer."""
    inborn = inborn_strategy(champion, "control")
    other = OS if inborn == SS else SS
    res, out = _run(champion, "inborn-kept", NAMES[other], lifetimes, seed, backend, th)
    kept = consistent_fraction(res.pairs["pair_choice"], res.pairs["pair_cue_side"], inborn)
    out.update(champion=champion.source, inborn=NAMES[inborn], inborn_consistent=kept)
    out["check"] = check("inborn_kept", kept, ">=", th.inborn_kept, out["seed"])
    return out


def stage_1(
    champion, lifetimes, seed, backend="auto", th=Thresholds(), random=None, silenced=True
) -> dict:
    inborn = inborn_strategy(champion)
    name = NAMES[inborn]
    res, run = _run(champion, "inborn", name, lifetimes, seed, backend, th)
    wm_seed = check_seed(seed, "random-assemblies")
    rand = random_wm(champion, inborn, random or lifetimes, wm_seed, backend)
    wm = {**wm_comparison(res.measures["E_wm"], rand, th.wm_quantile), "seed": wm_seed}
    run["all_pairs_correct"] = float(np.asarray(res.pairs["pair_rewarded"]).all(1).mean())
    checks = [
        check("pairs_correct", run["pairs_correct"], ">=", th.pairs_correct, run["seed"]),
        check("wm_above_random", wm["champion_mean"], ">", wm["random_quantile"], run["seed"]),
    ]
    if th.wm_at_least > 0:
        checks.append(check("wm_at_least", wm["champion_mean"], ">=", th.wm_at_least, run["seed"]))
    out = {"checks": checks, "inborn": run, "working_memory": wm}
    if silenced:
        out["wm_silenced"] = wm_silenced(champion, lifetimes, seed, backend, th)
        checks.append(out["wm_silenced"].pop("check"))
    return out


def wm_silenced(champion, lifetimes, seed, backend="auto", th=Thresholds()) -> dict:
    """A stage-1 champion with its working-memory agent silenced, under ``any`` rewards: does
    the robot still drive to an arm? Where it does, the memory only biases a motor that moves
    on its own, and a redesign that replaces the memory's output link has a working motor to
    start from; where it does not, the frozen motor needs that link to move at all."""
    agent = champion.experiment.measures.get("wm")
    _, out = _run(champion, "wm-silenced", "any", lifetimes, seed, backend, th, (agent,))
    out["agent"] = agent
    out["check"] = check("drives_without_wm", out["pairs_correct"], ">=", th.drives_without_wm,
                         out["seed"])  # fmt: skip
    return out


def stage_2(champion, lifetimes, seed, backend="auto", th=Thresholds()) -> dict:
    exp = champion.experiment
    reward = exp.measures.get("reward")
    if not reward:
        raise ExperimentError(
            f"stage 2: {champion.source} has no reward agent (measures.reward of its "
            "experiment, VTA in the redesign): not a stage-2 model (try --stage 1)"
        )
    t, checks, learning, lesion, reversal = exp.world.trials, [], {}, {}, {}
    for strategy in (OS, SS):
        name = NAMES[strategy]
        res, run = _run(champion, name, name, lifetimes, seed, backend, th)
        wsls = win_stay_lose_shift(
            *(res.pairs[f"pair_{k}"] for k in ("choice", "rewarded", "cue_side"))
        )
        learning[name] = {**run, "win_stay_lose_shift": wsls, "mode": learning_mode(wsls, th)}
        checks.append(check(f"{name}_success", run["success"], ">=", th.success, run["seed"]))
        _, lesion[name] = _run(
            champion, f"lesion-{name}", name, lifetimes, seed, backend, th, (reward,)
        )
    lesioned = lesion["os"]
    checks.append(check("lesion_os_success", lesioned["success"], "<=", th.lesion_success,
                        lesioned["seed"]))  # fmt: skip
    if t >= 2:
        for first, second in ((OS, SS), (SS, OS)):
            spec = reversal_spec(first, second, t)
            label = f"{NAMES[first]}>{NAMES[second]}"
            res, run = _run(champion, f"reversal-{label}", spec, lifetimes, seed, backend, th)
            reversal[label] = {**run, **readaptation(res.trial_correct, t // 2)}
    return {
        "checks": checks,
        "learning": learning,
        "lesion": {"agent": reward, **lesion},
        "reversal": reversal,
    }


def criteria(
    champion: rp.Champion,
    stage: str | int = "auto",
    lifetimes: int = 50,
    seed: int = 0,
    control: rp.Champion | None = None,
    backend: str = "auto",
    thresholds: Thresholds = Thresholds(),
    random_assemblies: int | None = None,
    on_progress: Callable[[str], None] | None = None,
) -> dict:
    """Every criterion and control number of a champion, one JSON-able dict (docs/criteria.md).

    ``stage``: 1, 2 or ``auto`` (:func:`detect_stage`). ``control``: a stage-1 champion whose
    inborn-answer control is added (stage 1 defaults to the champion itself).
    ``on_progress``: hears one line as each check starts.
    """
    token = _PROGRESS.set(on_progress)
    try:
        return _criteria(champion, stage, lifetimes, seed, control, backend, thresholds,
                         random_assemblies)  # fmt: skip
    finally:
        _PROGRESS.reset(token)


def _criteria(champion, stage, lifetimes, seed, control, backend, thresholds, random_assemblies):
    if str(stage) not in ("1", "2", "auto"):
        raise ExperimentError(f"stage {stage!r}: choose 1, 2 or auto")
    if isinstance(lifetimes, bool) or not isinstance(lifetimes, int) or lifetimes < 1:
        raise ExperimentError(f"lifetimes must be an integer >= 1, got {lifetimes!r}")
    check_seed(seed, "")
    if control is not None:
        inborn_strategy(control, "control")  # refuse a wrong control before any lifetime runs
    n = detect_stage(champion.experiment) if stage == "auto" else int(stage)
    th = thresholds
    out = {
        "champion": champion.source,
        "experiment": champion.experiment.name,
        "stage": n,
        "lifetimes": lifetimes,
        "seed": seed,
        "trials": champion.experiment.world.trials,
        "from_trial": th.from_trial,
        "build": build_class(resolve_backend(backend)),
        "champion_build": rp.champion_build(champion),
    }
    body = (
        stage_1(champion, lifetimes, seed, backend, th, random_assemblies)
        if n == 1
        else stage_2(champion, lifetimes, seed, backend, th)
    )
    control = control if control is not None else (champion if n == 1 else None)
    if control is not None:
        body["control"] = inborn_control(control, lifetimes, seed, backend, th)
        body["checks"].append(body["control"].pop("check"))
    out.update(body)
    out["passed"] = all_pass(out["checks"], "criterion")
    out["controls_as_expected"] = all_pass(out["checks"], "control")
    return out


def success_checks(
    champion: rp.Champion,
    stage: int,
    lifetimes: int,
    seed: int,
    backend: str = "auto",
    thresholds: Thresholds = Thresholds(),
    require: Sequence[str] = (),
) -> list[dict]:
    """A stage's success criterion alone, without the controls (what a study checks):
    stage 0, every pair of every lifetime under ``any`` reaches an arm; stage 1, the
    criteria of :func:`stage_1`; stage 2, every trial from ``from_trial`` on correct in
    enough lifetimes under OS and under SS. Each a :func:`check` dict. ``require``: controls
    that must pass as well (:data:`REQUIRABLE`, e.g. stage 1's ``drives_without_wm``)."""
    th = thresholds
    allowed = list(REQUIRABLE.get(stage, ()))
    unknown = sorted(set(require) - set(allowed))
    if unknown:
        what = f"stage {stage}: cannot require {unknown[0]!r}"
        raise ExperimentError(f"{what} (choose from {allowed or 'none'})")
    if stage == 0:
        _, run = _run(champion, "any", "any", lifetimes, seed, backend, th)
        return [check("pairs_reach_an_arm", run["pairs_correct"], ">=", 1.0, run["seed"])]
    if stage == 1:
        silenced = "drives_without_wm" in require
        return stage_1(champion, lifetimes, seed, backend, th, silenced=silenced)["checks"]
    if stage == 2:
        out = []
        for strategy in (OS, SS):
            name = NAMES[strategy]
            _, run = _run(champion, name, name, lifetimes, seed, backend, th)
            out.append(check(f"{name}_success", run["success"], ">=", th.success, run["seed"]))
        return out
    raise ExperimentError(f"stage {stage!r}: a study checks stage 0, 1 or 2")
