"""Tables of ``hcce criteria`` (docs/criteria.md): a result of
:func:`hcce.experiments.criteria.criteria` as (title, header, rows) for the CLI's rich output,
and as Markdown for docs (``--markdown``). Plain text; nothing is plotted."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hcce.brain.build_class import describe


def _fmt(x, percent: bool = False) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{x:.1%}" if percent else f"{x:.4g}"


def _runs(result: dict) -> list[tuple[str, dict]]:
    runs = [("inborn", result.get("inborn"))]
    runs += [(k, v) for k, v in result.get("learning", {}).items()]
    runs += [
        (f"{k}, {result['lesion']['agent']} silenced", v)
        for k, v in result.get("lesion", {}).items()
        if k != "agent"
    ]
    runs += [(f"reversal {k}", v) for k, v in result.get("reversal", {}).items()]
    if "wm_silenced" in result:
        runs.append((f"any, {result['wm_silenced']['agent']} silenced", result["wm_silenced"]))
    if "control" in result:
        runs.append((f"control {result['control']['champion']}", result["control"]))
    return [(label, run) for label, run in runs if run]


def trial_label(index: int, trials: int) -> str:
    """Column head of trial ``index`` (from 0) of ``trials``: past six trials only the number,
    so that 12 trial columns fit an 80-column terminal."""
    return f"trial {index + 1}" if trials <= 6 else str(index + 1)


def trial_table(trial_correct, success: Sequence[float]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of a replay's per-trial table: a row per lifetime (✓ correct, · not),
    then the per-trial success row; for the terminal and the HTML report alike."""
    correct = np.asarray(trial_correct, bool)
    n = correct.shape[1]
    header = ["lifetime", *(trial_label(t, n) for t in range(n))]
    rows = [[str(k), *("✓" if c else "·" for c in row)] for k, row in enumerate(correct)]
    return header, [*rows, ["success", *(f"{x:.0%}" for x in success)]]


def tables(result: dict, compact: bool = False) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table of a :func:`criteria` result. ``compact``: the
    per-trial table for an 80-column terminal (whole percentages, trial numbers only, no task
    and seed columns: the run names its task, ``--json`` has the seeds)."""
    mark = {True: "PASS", False: "FAIL", None: "n/a"}
    checks = [
        [
            c["name"],
            c["kind"],
            _fmt(c["value"]),
            f"{c['op']} {_fmt(c['threshold'])}",
            mark[c["passed"]],
            c["what"],
        ]
        for c in result["checks"]
    ]
    out = [("Checks", ["check", "kind", "value", "threshold", "result", "what"], checks)]
    runs = _runs(result)
    t = max(len(r["trial_success"]) for _, r in runs)
    if compact:
        pct = lambda x: "n/a" if x is None else f"{x:.0%}"  # noqa: E731
        rows = [
            [label, *(pct(x) for x in r["trial_success"]), *[""] * (t - len(r["trial_success"])),
             pct(r["pairs_correct"]), pct(r["success"])]
            for label, r in runs
        ]  # fmt: skip
        head = ["run", *(str(i + 1) for i in range(t)), "pairs", f"≥{result['from_trial']}"]
        title = (f"% of {result['lifetimes']} lifetimes correct per trial; pairs correct; "
                 f"every trial from trial {result['from_trial']} on")  # fmt: skip
        out.append((title, head, rows))
        return out + _more_tables(result)
    success = [
        [
            label,
            r["task"],
            *(_fmt(x, True) for x in r["trial_success"]),
            *[""] * (t - len(r["trial_success"])),
            _fmt(r["pairs_correct"], True),
            _fmt(r["success"], True),
            str(r["seed"]),
        ]
        for label, r in runs
    ]
    head = [
        "run",
        "task",
        *(trial_label(i, t) for i in range(t)),
        "pairs correct",
        f"from trial {result['from_trial']}",
        "seed",
    ]
    out.append((f"Success per trial over {result['lifetimes']} lifetimes", head, success))
    return out + _more_tables(result)


def _more_tables(result: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    out: list[tuple[str, list[str], list[list[str]]]] = []
    if "working_memory" in result:
        wm = result["working_memory"]
        q = f"random q{round(100 * wm['quantile'])}"
        out.append(
            (
                "Working memory (E_wm)",
                ["champion mean", "random mean", q, "random below champion", "random assemblies"],
                [
                    [
                        _fmt(wm["champion_mean"]),
                        _fmt(wm["random_mean"]),
                        _fmt(wm["random_quantile"]),
                        _fmt(wm["random_below_champion"], True),
                        str(wm["random_assemblies"]),
                    ]
                ],
            )
        )
    if result.get("learning"):
        rows = []
        for name, r in result["learning"].items():
            w = r["win_stay_lose_shift"]
            rows.append(
                [
                    name,
                    f"{_fmt(w['p_stay_after_win'], True)} ({w['wins']})",
                    f"{_fmt(w['p_shift_after_loss'], True)} ({w['losses']})",
                    _fmt(w["p_shift_vs_chance"]),
                    str(w["skipped"]),
                    r["mode"],
                ]
            )
        head = [
            "task",
            "P(stay | win) (wins)",
            "P(shift | loss) (losses)",
            "p(shift) vs chance",
            "skipped",
            "mode",
        ]
        out.append(("Win-stay / lose-shift (per cue, previous trial)", head, rows))
    if result.get("reversal"):
        rows = []
        for name, r in result["reversal"].items():
            a, b = r["all"], r["adapted_before_switch"]
            hist = " ".join(f"{k}:{v}" for k, v in a["histogram"].items())
            rows.append(
                [
                    name,
                    str(r["switch_trial"]),
                    _fmt(r["adapted_before"], True),
                    _fmt(a["readapted"], True),
                    _fmt(a["mean"]),
                    _fmt(a["median"]),
                    _fmt(b["readapted"], True),
                    _fmt(b["mean"]),
                    hist,
                ]
            )
        head = [
            "reversal",
            "switch at trial",
            "adapted before",
            "re-adapted",
            "mean trials",
            "median trials",
            "re-adapted (adapted before)",
            "mean (adapted before)",
            "trials to re-adapt: lifetimes",
        ]
        out.append(("Reversal within one lifetime", head, rows))
    return out


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def markdown(result: dict) -> str:
    """The tables of a :func:`criteria` result as Markdown, for docs."""
    lines = [
        f"# Criteria: {result['champion']} (stage {result['stage']})",
        "",
        f"{result['lifetimes']} fresh lifetimes per check, seed {result['seed']}, "
        f"T = {result['trials']}; criteria passed: {_fmt(result['passed'])}, controls as "
        f"expected: {_fmt(result['controls_as_expected'])}.",
        "",
        f"Ran on: {describe(result.get('build'))}; champion made on: "
        f"{describe(result.get('champion_build'))}.",
        "",
    ]
    for title, head, rows in tables(result):
        lines += [f"## {title}", "", _md_row(head), "|" + "---|" * len(head)]
        lines += [_md_row(row) for row in rows]
        lines.append("")
    return "\n".join(lines)
