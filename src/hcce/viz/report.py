"""``hcce report``: one self-contained HTML page about a run (model.md §1, §5–§7; docs/report.md).

Sections: the run's facts; the species tree (Fig. 4 of the paper) with sizes, frozen / seeded /
new and the IDs each level uses of the one below; fitness per species per epoch; the measures
of each epoch's best assembly; the champion's structure per agent (Fig. 1); its activation
patterns for the states of eq. (4)–(6); the paper's Figs. 5–6 under OS and SS rewards with the
per-trial correctness over fresh lifetimes (:mod:`hcce.experiments.replay`).

A section that cannot be drawn (no epoch finished yet, no champion, a file of another format)
becomes a note saying what is missing; the rest is still shown. matplotlib is imported lazily.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hcce import store
from hcce.brain.build_class import describe as describe_build
from hcce.errors import HcceError
from hcce.store import atomic, latest_build
from hcce.viz import html as h

TASKS = ("os", "ss")  # the paper's Figs. 5-6
_RECOVERABLE = (ValueError, OSError, KeyError)


class _Run:
    """What could be read of a run directory; every failure becomes a note."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.notes: list[str] = []
        self.info: dict = {}
        self.summary: dict | None = None
        self.exp: Any = None
        self.metrics: Any = None
        self.champion: Any = None
        if not path.is_dir():
            raise store.StoreError(f"{path}: no such run directory")
        if not (path / "run.json").is_file():
            raise store.StoreError(f"{path}: not an hcce run directory (no run.json)")
        try:
            run = store.RunDir.open(path)
            self.info = run.info
            self.summary = run.summary()
        except _RECOVERABLE as exc:
            self.notes.append(f"run record: {exc}; showing what can still be read")
            self.info = _raw_json(path / "run.json")
            self.summary = _raw_json(path / "summary.json") or None
        self._experiment()
        try:
            if not (path / "metrics.sqlite").is_file():
                raise store.StoreError("no epoch has finished yet (no metrics.sqlite)")
            self.metrics = store.Metrics(path / "metrics.sqlite", readonly=True)
            if len(self.metrics.epochs()["epoch"]) == 0:
                self.notes.append("no epoch has finished yet: fitness and measures come later")
        except _RECOVERABLE as exc:
            self.notes.append(f"metrics: {exc}")
        self._champion()

    def _experiment(self) -> None:
        from hcce.experiments.spec import experiment_from_text

        config = self.path / "config.toml"
        try:
            self.exp = experiment_from_text(config.read_text(encoding="utf-8"), str(config))
        except _RECOVERABLE as exc:
            self.notes.append(f"experiment: {exc} (no species tree, structure or replay)")

    def _champion(self) -> None:
        from hcce.experiments import replay as rp

        try:
            self.champion = rp.load(str(self.path))
        except _RECOVERABLE as exc:
            status = self.info.get("status", "unknown")
            self.notes.append(
                f"champion: {exc} (run status {status}); the structure, activation and trial "
                "sections need one"
            )


def _raw_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


# ---- sections ---------------------------------------------------------------------------
def _facts(r: _Run) -> str:
    info, summary = r.info, r.summary or {}
    meta = info.get("meta") or {}
    machine = info.get("machine") or {}
    command = meta.get("command") or " ".join(info.get("command") or [])
    host = f"{machine.get('hostname')} ({machine.get('platform')})"
    rows: list[tuple[str, object]] = [
        ("run", str(r.path)),
        ("experiment", info.get("name")),
        ("description", getattr(r.exp, "description", None)),
        ("command", command),
        ("seed", info.get("seed")),
        ("commit", f"{info.get('commit')}{' (dirty)' if info.get('dirty') else ''}"),
        ("hcce", info.get("hcce_version")),
        ("machine", f"{machine.get('processor')}, {machine.get('cpu_count')} CPUs, {host}"),
        ("brain", (info.get("backend") or {}).get("brain")),
        ("build class (latest epochs)", describe_build(latest_build(info))),
        ("status", info.get("status")),
        ("started / finished", f"{info.get('started')} / {info.get('finished')}"),
        ("resumes", len(info.get("resumes") or [])),
        ("epochs", f"{summary.get('epochs', '—')} of {meta.get('epochs', '—')} planned"),
    ]
    if r.metrics is not None:
        ep = r.metrics.epochs()
        rows += [
            ("epochs logged", len(ep["epoch"])),
            ("evaluations", int(np.nansum(ep["evaluations"]))),
            ("wall time (epochs)", f"{np.nansum(ep['wall_time']):.1f} s"),
        ]
    rows += [("wall time (run)", summary.get("wall_seconds")),
             ("best score (epochs)", summary.get("best_score"))]  # fmt: skip
    out = h.facts(rows)
    record = getattr(r.champion, "record", None)
    if record:
        re = record.get("reevaluation") or {}
        lifetimes = re.get("lifetime_scores") or []
        candidates = re.get("candidate_scores") or []
        out += "<h3>Champion re-evaluation</h3>" + h.facts(
            [
                ("score (mean over fresh lifetimes)", re.get("score")),
                ("lifetimes", len(lifetimes)),
                ("lifetime scores", ", ".join(h.fmt(float(x), 3) for x in lifetimes)),
                ("candidate scores", ", ".join(h.fmt(float(x), 3) for x in candidates)),
                ("IDs", ", ".join(f"{k}={v}" for k, v in (record.get("ids") or {}).items())),
            ]
        )
    return out


def _tree(r: _Run, stats: dict) -> str:
    from hcce.experiments.summary import species_tree
    from hcce.viz.species import origin_class, species_tree_figure

    if r.exp is None:
        return h.note("the experiment could not be read, so there is no species tree")

    def used(name: str) -> float | None:
        s = stats.get(name, {}).get("")
        v = s["distinct_ids_used"] if s is not None and len(s["epoch"]) else None
        return None if v is None or np.isnan(v[-1]) else int(v[-1])

    def node(n: Any, parent: str | None) -> str:
        kind = "CG" if n.kind == "cg" else "PS"
        ids = used(n.name)
        ids_text = ""
        if parent is not None and ids is not None:
            ids_text = f" — {parent} uses {ids} of its {n.size} IDs"
        kids = "".join(node(c, n.name) for c in n.children)
        return (
            f'<li data-species="{h.esc(n.name)}"><b>{h.esc(n.name)}</b> '
            f'<span class="kind">{kind}, {n.size} individuals</span> '
            f'<span class="badge {origin_class(n.origin)}">{h.esc(n.origin)}</span>'
            f"{h.esc(ids_text)}" + (f"<ul>{kids}</ul>" if kids else "") + "</li>"
        )

    root = species_tree(r.exp, (r.info.get("meta") or {}).get("source_species"))
    counts = {name: k for name in stats if (k := used(name)) is not None}
    return (
        h.figure(species_tree_figure(root, counts), "species tree")
        + '<ul class="tree">'
        + node(root, None)
        + "</ul>"
        "<p class=kind>IDs used: distinct IDs of the species that its parent CG's population "
        "holds at the last logged epoch.</p>"
    )


def _tree_order(r: _Run) -> list[str] | None:
    if r.exp is None:
        return None
    from hcce.experiments.summary import species_tree

    out: list[str] = []

    def walk(n: Any) -> None:
        out.append(n.name)
        for c in n.children:
            walk(c)

    walk(species_tree(r.exp, (r.info.get("meta") or {}).get("source_species")))
    return out


def _evolution(r: _Run, stats: dict, keep: dict) -> str:
    """The fitness section; its figures are also left in ``keep`` (by PNG name) so that
    ``--figures`` saves the very figures the page shows instead of drawing them again."""
    from hcce.viz.fitness import fitness_figure, measures_figure, read_measures

    if r.metrics is None:
        return h.note("the metrics database could not be read (see the notes above)")
    if not stats:
        return h.note("no fitness logged yet (no epoch finished)")
    keep["fitness.png"] = fitness_figure(stats, _tree_order(r))
    out = h.figure(keep["fitness.png"], "fitness per species per epoch")
    if all(set(per) == {""} for per in stats.values()):
        out += "<p class=kind>Fitness is eq. (1)'s product over tasks (the engine logs no " \
               "per-task fitness).</p>"  # fmt: skip
    measures = read_measures(r.metrics)
    out += "<h3>Measures of each epoch's best assembly</h3>"
    if measures:
        keep["measures.png"] = measures_figure(measures)
        out += h.figure(keep["measures.png"], "measures of the best assembly per epoch")
    else:
        out += h.note("no measures logged")
    ep = r.metrics.epochs()
    cols = ("evaluations", "assemblies", "coverage", "best_score", "wall_time")
    out += "<h3>Epochs</h3>" + h.table(
        ("epoch", *cols),
        [(int(e), *(ep[c][i] for c in cols)) for i, e in enumerate(ep["epoch"])],
    )
    return out


def _structure(r: _Run) -> str:
    from hcce.viz.structure import network_structure, structure_figure

    spec = r.champion.experiment.model
    out = []
    for name, agent in network_structure(spec, r.champion.genomes).items():
        out.append(f"<h3>{h.esc(name)}</h3>")
        out.append(h.figure(structure_figure(agent), f"structure of {name}"))
        out.append(h.table(
            ("set", "radius", "rule", "η", "gain", "w0", "synapses"),
            [(s.name, s.radius, f"{s.rule} {s.rule_name}", s.eta, s.gain, s.w0, s.synapses)
             for s in agent.sets],
        ))  # fmt: skip
        out.append(h.table(
            ("population", "grid", "alpha", "beta", "theta"),
            [(p, "×".join(map(str, agent.e_grid if p == "E" else agent.i_grid)), v["alpha"],
              v["beta"], v["theta"]) for p, v in agent.neurons.items()],
        ))  # fmt: skip
        if agent.links:
            out.append(h.table(
                ("link onto " + name, "active terminals"),
                [(lk.name, f"{lk.n_active} of {len(lk.active)}") for lk in agent.links],
            ))  # fmt: skip
    return "".join(out)


def _agent_kinds(exp: Any) -> list[tuple[str, str]]:
    from hcce.experiments.evaluator import measure_config

    mc = measure_config(exp)
    kinds = [(a, k) for a, k in ((mc.wm_agent, "wm"), (mc.c_agent, "choice"),
                                 (mc.r_agent, "reward")) if a is not None]  # fmt: skip
    measured = {a for a, _ in kinds}
    return kinds + [(a.name, "wm") for a in exp.model.agents if a.name not in measured]


def _behaviour(r: _Run, lifetimes: int, seed: int, backend: str) -> tuple[str, str]:
    """(activation section, trial section) from one replay per task."""
    from hcce.experiments import replay as rp
    from hcce.viz.activity import KINDS, heatmap_figure, state_patterns

    champ = r.champion
    world = champ.experiment.world
    acts, trials = [], []
    for task in TASKS:
        res = rp.replay(champ, task, lifetimes, seed, (), backend, trace=True)
        acts.append(f"<h3>{task.upper()} rewards ({lifetimes} fresh lifetimes)</h3>")
        for agent, kind in _agent_kinds(champ.experiment):
            grid = champ.experiment.model.agent(agent).e_grid
            pats = state_patterns(res.trace, res.pairs, agent, kind)
            title = f"{agent}, {task.upper()}: by {KINDS[kind]}"
            acts.append(
                h.figure(heatmap_figure(pats, grid, title), f"activation of {agent}, {task}")
            )
        trials.append(_trials_html(res, world))
    return "".join(acts), "".join(trials)


def _trials_html(res: Any, world: Any) -> str:
    """One replay (a task's fresh lifetimes) as the trial section shows it: the paper's
    Figs. 5-6 layout, the per-trial table, success from the third trial on, the measures."""
    from hcce.experiments.criteria import replay_numbers
    from hcce.viz.criteria import trial_table
    from hcce.viz.trials import trial_figure

    got = replay_numbers(res)
    out = [f"<h3>{res.task.upper()} rewards</h3>",
           f"<p>Replayed on: {h.esc(describe_build(res.build))}.</p>",
           h.figure(trial_figure(res, world), f"Fig. 5-6 layout, {res.task}")]  # fmt: skip
    header, rows = trial_table(res.trial_correct, got["trial_success"])
    out.append(h.table(header, rows))
    later, n = got["all_trials_from_third"], got["lifetimes"]
    if later is not None:
        out.append(
            f"<p>Correct in every trial from the third on: {later:.0%} of {n} lifetimes.</p>"
        )
    out.append(h.table(("measure", "mean over lifetimes"), sorted(got["measures"].items())))
    return "".join(out)


def _replays_html(shown: Shown) -> str:
    """Replays handed over by the caller (``hcce demo``'s of the shipped champion), rendered
    as the trial section renders the run's own: nothing is replayed again."""
    return f"<p>{h.esc(shown.about)}</p>" + "".join(
        _trials_html(res, shown.world) for res in shown.replays.values()
    )


# The report's sections, in order: anchor -> (title, one sentence on what it shows and how
# to read it). The table of contents is this table.
SECTIONS = {
    "facts": ("Run", "Where, when and how the run was made: code, seed, machine, build class, "
              "epochs."),
    "species": ("Species tree", "The hierarchy: each CG species assembles members (PS agents "
                "and links, or other CGs) by ID; its best fitness at the last epoch beside it."),
    "fitness": ("Evolution", "Best, mean and median fitness of every species per epoch (eq. 1: "
                "the product over tasks of the best over the assemblies an individual joined). "
                "Where every fitness is 0, selection ran on the secondary score (path "
                "progress), shown with the measures."),
    "structure": ("Champion structure", "The champion decoded: per agent its synapse sets "
                  "(radius, rule, learning rate, gain) and neuron parameters, and where each "
                  "link's axons land."),
    "activity": ("Activation patterns", "The champion's excitatory activations over fresh "
                 "lifetimes, per agent: the patterns its measures (E_wm, E_c, E_r) score."),
    "trials": ("Trials (Figs. 5–6)", "The paper's Figs. 5-6: the champion's paths trial by "
               "trial on fresh lifetimes under each of its tasks' strategies, and how often "
               "each trial was correct."),
    "shown": ("Also shown", "Replays its caller made of another champion (hcce demo: the "
              "shipped stage-2 champion), drawn as the trials above."),
}  # fmt: skip


@dataclass(frozen=True)
class Shown:
    """Replays a caller hands to the report (task -> :class:`~hcce.experiments.replay.Replay`
    with its trace), of a champion of ``world``, with one sentence on what they are."""

    about: str
    world: Any
    replays: Mapping[str, Any]


def _section(anchor: str, build: Callable[[], str], notes: list[str]) -> str:
    title, intro = SECTIONS[anchor]
    try:
        body = build()
    except _RECOVERABLE as exc:
        notes.append(f"{title}: {exc}")
        body = h.note(f"this section could not be drawn: {exc}")
    return (f'<section id="{anchor}"><h2>{h.esc(title)}</h2>'
            f'<p class="kind">{h.esc(intro)}</p>{body}</section>')  # fmt: skip


def build_report(
    run_dir: str | Path,
    *,
    lifetimes: int = 10,
    seed: int = 0,
    backend: str = "auto",
    keep: dict | None = None,
    shown: Shown | None = None,
) -> tuple[str, list[str]]:
    """The report's HTML text and the notes on what is missing; the evolution figures are
    left in ``keep`` when given (:func:`_evolution`); ``shown``: replays of another champion
    the caller already made, in a last section."""
    keep = {} if keep is None else keep
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        raise HcceError("hcce report draws with matplotlib: pip install 'hcce[plot]'")
    r = _Run(Path(run_dir))
    from hcce.viz.fitness import read_fitness

    stats = read_fitness(r.metrics) if r.metrics is not None else {}
    notes = r.notes
    sections = [
        _section("facts", lambda: _facts(r), notes),
        _section("species", lambda: _tree(r, stats), notes),
        _section("fitness", lambda: _evolution(r, stats, keep), notes),
    ]
    missing = h.note("the run has no champion to show (see the notes above)")
    if r.champion is not None:
        sections.append(_section("structure", lambda: _structure(r), notes))
        try:
            acts, trials = _behaviour(r, lifetimes, seed, backend)
        except _RECOVERABLE as exc:
            notes.append(f"replay of the champion: {exc}")
            acts = trials = h.note(f"the replay of the champion failed: {exc}")
    else:
        sections.append(_section("structure", lambda: missing, notes))
        acts = trials = missing
    sections.append(_section("activity", lambda: acts, notes))
    sections.append(_section("trials", lambda: trials, notes))
    if shown is not None:
        sections.append(_section("shown", lambda: _replays_html(shown), notes))
    if r.metrics is not None:
        r.metrics.close()
    name = r.info.get("name") or r.path.name
    head = f"<h1>hcce report: {h.esc(name)}</h1>" + _contents(shown is not None)
    if notes:
        head += "".join(h.note(n) for n in notes)
    return h.page(f"hcce report: {name}", head + "".join(sections)), notes


def _contents(shown: bool = False) -> str:
    """The table of contents: every section, by its anchor and title."""
    links = "".join(
        f'<li><a href="#{a}">{h.esc(title)}</a></li>'
        for a, (title, _) in SECTIONS.items()
        if shown or a != "shown"
    )
    return f'<nav class="contents"><ul>{links}</ul></nav>'


def _to_palette(path: Path) -> None:
    """Rewrite a PNG with a 32-colour palette: line plots stay legible at a quarter the size
    (Pillow comes with matplotlib)."""
    from PIL import Image

    with Image.open(path) as image:
        small = image.convert("RGB").quantize(colors=32)
    small.save(path, format="PNG", optimize=True)


def write_evolution_figures(run_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """The report's fitness and best-assembly measure curves as ``fitness.png`` and
    ``measures.png`` in ``out_dir`` (for docs, e.g. docs/reproduction.md); returns the paths."""
    from hcce.viz.fitness import read_fitness

    r = _Run(Path(run_dir))
    if r.metrics is None or not len(r.metrics.epochs()["epoch"]):
        raise _no_fitness(run_dir)
    figures: dict = {}
    _evolution(r, read_fitness(r.metrics), figures)  # the report's own figures, page discarded
    return save_pngs(figures, out_dir)


def _no_fitness(run_dir: str | Path) -> HcceError:
    return HcceError(f"{run_dir}: no epoch has finished yet, no fitness to draw")


def save_pngs(figures: dict, out_dir: str | Path) -> list[Path]:
    """Each figure as ``out_dir/NAME`` (PNG, 80 dpi, palette), written atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures.items():
        tmp = out / f".{name}.tmp"
        fig.savefig(tmp, format="png", dpi=80)
        _to_palette(tmp)
        tmp.replace(out / name)
        paths.append(out / name)
    return paths


def write_report(
    run_dir: str | Path,
    out_html: str | Path | None = None,
    *,
    lifetimes: int = 10,
    seed: int = 0,
    backend: str = "auto",
    on_note: Callable[[str], None] | None = None,
    figures_dir: str | Path | None = None,
    on_figure: Callable[[Path], None] | None = None,
    shown: Shown | None = None,
) -> Path:
    """Write the report of ``run_dir`` (default ``RUN/report.html``); returns its path. With
    ``figures_dir``, the page's fitness and measure figures are saved there too
    (``fitness.png``, ``measures.png``; ``on_figure`` hears each path)."""
    out = Path(out_html) if out_html is not None else Path(run_dir) / "report.html"
    atomic.check_writable(out.parent)  # a read-only run directory: one line, before the work
    keep: dict = {}
    text, notes = build_report(
        run_dir, lifetimes=lifetimes, seed=seed, backend=backend, keep=keep, shown=shown
    )
    atomic.write_text(out, text)
    for n in notes:
        if on_note is not None:
            on_note(n)
    if figures_dir is not None:
        if "fitness.png" not in keep:
            raise _no_fitness(run_dir)
        for path in save_pngs(keep, figures_dir):
            if on_figure is not None:
                on_figure(path)
    return out
