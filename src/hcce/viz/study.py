"""A study's results for a reader (docs/studies.md): the run-time distribution as an ECDF of
evaluations to success per stage, and one self-contained HTML page with the per-seed table,
the success rates with their Wilson 95% intervals, and the figure. matplotlib is imported
lazily (the ``plot`` extra)."""

from __future__ import annotations

from typing import Any

from hcce.experiments.study import ecdf, met_label
from hcce.viz import html as h


def ecdf_figure(data: dict) -> Any:
    """Per stage, the fraction of its runs that succeeded within E evaluations (a step per
    success; runs that failed keep the curve below 1): the run-time distribution."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.add_subplot()
    stages = list(dict.fromkeys(r["stage"] for r in data["results"]))
    for stage in stages:
        runs = [r for r in data["results"] if r["stage"] == stage]
        met = [r["evaluations"] for r in runs if r["met"]]
        if not met:
            ax.plot([], [], label=f"{stage}: 0/{len(runs)} met")
            continue
        x, y = ecdf(met)
        y = y * len(met) / len(runs)  # out of every run of the stage, not only the successes
        ax.step([0, *x], [0, *y], where="post", label=f"{stage}: {len(met)}/{len(runs)} met")
    ax.set_xlabel("evaluations to success (a run's epochs and its checks)")
    ax.set_ylabel("fraction of runs succeeded")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"study {data['study']}: run-time distribution", fontsize=10)
    return fig


def study_page(data: dict) -> str:
    """The study as one HTML page (figure embedded)."""
    rates = [
        (name, f"{r['met']}/{r['runs']}", f"{r['wilson95'][0]:.0%}–{r['wilson95'][1]:.0%}")
        for name, r in data["rates"].items()
    ]
    rows = []
    for r in data["results"]:
        test = ", ".join(
            f"{c['name']} {h.fmt(c['value'], 3)}"
            for c in r["test"]["checks"]
            if c["value"] is not None
        )
        build = r.get("build") or {}
        rows.append((r["seed"], r["stage"], met_label(r), r["epochs"],
                     f"{r['evaluations']:,}", f"{r.get('wall_seconds', 0) / 60:.1f}",
                     build.get("cpu", "?"), test, r.get("command", "")))  # fmt: skip
    body = (
        f"<h1>Study {h.esc(data['study'])}</h1>"
        f"<p>{len(data['seeds'])} seeds: {h.esc(', '.join(map(str, data['seeds'])))}. A stage "
        "is met when its check passes on fresh lifetimes; the test numbers are measured once, "
        "after the run stopped, on lifetimes nothing else used.</p>"
        "<h2>Success rates</h2>"
        + h.table(("stage", "met", "Wilson 95%"), rates)
        + "<h2>Evaluations to success</h2>"
        + h.figure(ecdf_figure(data), "run-time distribution")
        + "<h2>Per seed and stage</h2>"
        + h.table(
            (
                "seed",
                "stage",
                "met",
                "epochs",
                "evaluations",
                "wall min",
                "CPU",
                "test",
                "reproduce",
            ),
            rows,
        )
    )
    return h.page(f"study {data['study']}", body)
