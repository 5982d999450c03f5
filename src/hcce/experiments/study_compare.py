"""Two studies of the same stages set beside each other seed by seed (``hcce study compare``):
is a change (a setting, a build, a method) worse, better, or not told apart?

A pair is one seed's run of one stage in both studies, so the two sides share the seed's
sources and random streams and differ only in what the studies change. Three comparisons,
each over the pairs that can give it:

- **success** (pairs ended on both sides): each side's rate with its Wilson 95% interval,
  and the pairs split into both met, only A, only B, neither; the discordant pairs' exact
  two-sided sign test (McNemar's exact test) asks whether one side meets more often;
- **progress** (every pair both sides have epochs of, ended or still running): the best
  score so far (the top level's score of each epoch's best assembly, the number ``hcce run``
  prints) at the last epoch both have reached, A higher, B higher or equal, with the same
  sign test over the unequal pairs;
- **checks** (the stop-at-success checks both sides ran at the same epoch): each check's
  value on both sides, e.g. OS and SS success at epoch 10, 20, ...

Few seeds give wide intervals and large p: "not told apart" is all a 5-seed study can say
unless the difference is large (docs/studies.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hcce.experiments import study as st


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided sign test of ``wins`` against ``losses`` (ties left out): the
    probability, with either side equally likely to win each pair, of a split at least as
    uneven; 1.0 with no unequal pairs."""
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(wins, losses) + 1)) / 2**n
    return min(1.0, 2 * tail)


def _progress(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """A run's epochs and best score so far at each (empty before its first epoch)."""
    path = run_dir / "metrics.sqlite"
    if not path.exists():
        return np.zeros(0, int), np.zeros(0)
    from hcce.store.metrics import Metrics

    with Metrics(path, readonly=True) as metrics:  # a running run's too: read-only
        epochs = metrics.epochs()
    scores = np.nan_to_num(np.asarray(epochs["best_score"], float), nan=0.0)
    return np.asarray(epochs["epoch"], int), np.maximum.accumulate(scores)


def _checks(study_dir: Path, seed: int, stage: str) -> dict[int, dict[str, float]]:
    """The stop-at-success checks a seed's stage ran: epoch -> {check name: value}."""
    data = st.read_json(study_dir / f"seed-{seed}" / f"{stage}.checks.json") or {}
    return {int(e): {c["name"]: c["value"] for c in v["checks"]} for e, v in data.items()}


def _side(study_dir: Path, seed: int, stage: str) -> dict:
    """One side of a pair: its result where the run has ended, its progress either way."""
    result = st.read_json(study_dir / f"seed-{seed}" / f"{stage}.json")
    epochs, best = _progress(study_dir / f"seed-{seed}" / stage)
    return {
        "ended": result is not None,
        "met": None if result is None else bool(result["met"]),
        "outcome": st.met_label(result) if result else "running" if epochs.size else "not started",
        "epochs": int(epochs[-1]) + 1 if epochs.size else 0,
        "epoch_index": epochs,
        "best_so_far": best,
        "checks": _checks(study_dir, seed, stage),
    }


def _best_at(side: dict, epoch: int) -> float:
    """The best score so far at ``epoch`` (inclusive)."""
    at = side["epoch_index"] <= epoch
    return float(side["best_so_far"][at][-1]) if at.any() else 0.0


def compare(study_a: st.Study, dir_a, study_b: st.Study, dir_b) -> dict:
    """Every pair of the stages both studies have (matched by name) on the seeds both list,
    and the three comparisons per stage (module docstring)."""
    dir_a, dir_b = Path(dir_a), Path(dir_b)
    names_b = {s.name for s in study_b.stages}
    stages = [s.name for s in study_a.stages if s.name in names_b]
    seeds = [s for s in study_a.seeds if s in set(study_b.seeds)]
    out = {"a": study_a.name, "b": study_b.name, "seeds": seeds, "stages": {}}
    for stage in stages:
        pairs, split = [], {"both": 0, "a_only": 0, "b_only": 0, "neither": 0}
        higher = {"a": 0, "b": 0, "equal": 0}
        for seed in seeds:
            a, b = _side(dir_a, seed, stage), _side(dir_b, seed, stage)
            pair = {"seed": seed, **{f"{k}_{side}": v[k] for side, v in (("a", a), ("b", b))
                                     for k in ("met", "outcome", "epochs")}}  # fmt: skip
            if a["ended"] and b["ended"]:
                key = {(True, True): "both", (True, False): "a_only", (False, True): "b_only"}
                split[key.get((a["met"], b["met"]), "neither")] += 1
            common = min(a["epochs"], b["epochs"]) - 1
            if common >= 0:
                pa, pb = _best_at(a, common), _best_at(b, common)
                higher["a" if pa > pb else "b" if pb > pa else "equal"] += 1
                pair.update(common_epoch=common, best_a=pa, best_b=pb)
            pair["checks"] = {
                e: {"a": a["checks"][e], "b": b["checks"][e]}
                for e in sorted(set(a["checks"]) & set(b["checks"]))
            }
            pairs.append(pair)
        rates = {}
        for side in ("a", "b"):
            ended = [p[f"met_{side}"] for p in pairs if p[f"met_{side}"] is not None]
            k = sum(ended)
            rates[side] = {"met": k, "runs": len(ended), "wilson95": list(st.wilson(k, len(ended)))}
        out["stages"][stage] = {
            "pairs": pairs,
            "rates": rates,
            "success": {**split, "sign_test_p": sign_test(split["a_only"], split["b_only"])},
            "progress": {**higher, "sign_test_p": sign_test(higher["a"], higher["b"])},
        }
    return out
