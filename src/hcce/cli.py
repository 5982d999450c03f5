"""The ``hcce`` command line: thin, calls importable functions of the modules (docs/model.md §1).

XLA flags are set before JAX is imported (docs/model.md §10), so nothing here imports JAX at module
level; each command imports what it needs. Bad input gets one line on stderr and exit code 2.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import signal
import sys
import threading
from pathlib import Path

import rich.markup
import typer
from rich.console import Console
from rich.table import Table
from rich.tree import Tree
from typer.core import TyperGroup

from hcce import __version__
from hcce.errors import HcceError
from hcce.xla_setup import configure_cli_compilation_cache, configure_host_devices

# click's error classes, as whichever click Typer runs on (its own copy in recent versions)
_USAGE_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
_CLICK_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


class _OneLineUsageErrors(TyperGroup):
    """A wrong argument or option (click's usage errors) as one line on stderr, exit code 2,
    like every other input error, instead of a usage panel."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except _USAGE_ERROR as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "hcce"
            where = " ".join(["hcce", *where.split()[1:]])  # the program as the user calls it
            hint = f" (see {where} --help)"
            errors.print(f"[red]error:[/] {rich.markup.escape(where)}: "
                         f"{rich.markup.escape(exc.format_message())}{hint}",
                         highlight=False, soft_wrap=True)  # fmt: skip
            sys.exit(2)
        except typer.Abort:
            errors.print("aborted", highlight=False)
            sys.exit(130)
        except _CLICK_ERROR as exc:
            exc.show()
            sys.exit(exc.exit_code)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=_OneLineUsageErrors,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
    help="Hierarchical Cooperative CoEvolution of brain-inspired cognitive systems.",
)
console = Console()
errors = Console(stderr=True)

# Benchmarks live inside the package (docs/model.md §2); name -> module with run(quick, console).
BENCHMARKS = {
    "rollout": "hcce.bench.rollout",
    "network": "hcce.bench.network",
    "world": "hcce.bench.world",
    "coevo": "hcce.coevo.bench",
    "parallel": "hcce.bench.parallel",
    "epoch": "hcce.bench.epoch",
    "peers": "hcce.bench.peers",  # Brian2 beside us: pip install 'hcce[bench]'
}


def _fail(message: str) -> typer.Exit:
    # The message is text, not markup: "[species.X]" in it must print as written.
    errors.print(f"[red]error:[/] {rich.markup.escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(2)


def _interrupted(exc, again: str) -> typer.Exit:
    """A run stopped by its user (runner.Interrupted): what it keeps and the command that
    goes on with it, one line on stderr; exit code 130."""
    errors.print(f"interrupted: {rich.markup.escape(str(exc.out))} keeps its {exc.epochs} "
                 f"complete epochs; go on with: {rich.markup.escape(again)}", highlight=False,
                 soft_wrap=True)  # fmt: skip
    return typer.Exit(130)


@contextlib.contextmanager
def sigterm_stops_like_ctrl_c():
    """SIGTERM (``kill PID``, a cluster scheduler ending a job: SLURM's ``scancel`` or time
    limit) stops a command as Ctrl-C does: a run keeps its complete epochs, is marked
    interrupted and says how to go on. A second SIGTERM ends the process at once (a run still
    resumes from its last complete epoch: checkpoints are written whole or not at all)."""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set a handler (and receives the signal)
        return

    def stop(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def friendly(fn):
    """Input errors (:class:`hcce.errors.HcceError`, a missing or unreadable file) as one
    line on stderr, exit code 2; anything else is a bug and shows as one. SIGTERM stops the
    command as Ctrl-C does (:func:`sigterm_stops_like_ctrl_c`)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from hcce.experiments.runner import Interrupted, OtherBuild

        try:
            with sigterm_stops_like_ctrl_c():
                return fn(*args, **kwargs)
        except Interrupted as exc:
            raise _interrupted(exc, f"hcce resume {exc.out}") from None
        except OtherBuild as exc:
            raise _fail(f"{exc}; --allow-other-build goes on anyway (recorded)") from None
        except (HcceError, FileNotFoundError, PermissionError) as exc:
            raise _fail(str(exc)) from None

    return wrapper


def _note(text: str) -> None:
    errors.print(f"[yellow]note:[/] {rich.markup.escape(text)}", highlight=False, soft_wrap=True)


def _print_builds(ran_on: dict, made_on: dict | None) -> None:
    from hcce.brain.build_class import describe

    console.print(f"  ran on: {rich.markup.escape(describe(ran_on))}", highlight=False)
    console.print(f"  champion made on: {rich.markup.escape(describe(made_on))}", highlight=False)


def _writable(file: Path | None, option: str, *, directory: bool = False) -> None:
    """Refuse, before any work, an output this process cannot write (a read-only run
    directory, a missing parent): one line naming the option and the place."""
    from hcce.store import StoreError
    from hcce.store.atomic import check_writable

    if file is None:
        return
    where = Path(file) if directory else Path(file).parent
    if not directory and not where.is_dir():
        raise HcceError(f"{option} {file}: no such directory {where}")
    try:
        check_writable(where)
    except StoreError as e:
        raise HcceError(f"{option} {file}: {e}; write it elsewhere") from None


def _needs_plot(option: str) -> None:
    """An option that draws needs the ``plot`` extra: say so before any work."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        raise HcceError(f"{option} draws with matplotlib, not installed: pip install 'hcce[plot]'")


def _sources(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise HcceError(f"--source {item!r}: expected NAME=RUN_DIR or NAME=CHAMPION")
        out[name] = path
    return out


@app.command("list")
@friendly
def list_shipped() -> None:
    """List the shipped experiments, champions and studies, one line each, with where each
    comes from."""
    from hcce import store
    from hcce.experiments import compose

    table = Table(title="shipped experiments (hcce run NAME)", box=None, show_header=True)
    for column in ("name", "from", "what"):
        table.add_column(column, overflow="fold")
    for name in compose.builtin_names():
        layers = compose.layers_of(f"shipped:{name}")
        base = layers[-2].source.removeprefix("shipped:") if len(layers) > 1 else None
        data = compose.resolve_layers(layers).data
        table.add_row(name, f"extends {base}" if base else "base", data.get("description", ""))
    console.print(table)
    table = Table(title="shipped champions (hcce replay NAME)", box=None, show_header=True)
    for column in ("name", "made by"):
        table.add_column(column, overflow="fold")
    for name in store.shipped_champions():
        record = store.load_champion(f"shipped:{name}").record
        commit, day = str(record.get("commit"))[:7], str(record.get("created"))[:10]
        made = f"hcce run {record.get('experiment')}, seed {record.get('seed')}, {commit}, {day}"
        table.add_row(name, made)
    for alias, target in sorted(store.ALIASES.items()):
        table.add_row(alias, f"an older name of {target}")
    console.print(table)
    from hcce.experiments.study import load_study, shipped_studies

    table = Table(title="shipped studies (hcce study run NAME)", box=None, show_header=True)
    for column in ("name", "stages", "seeds"):
        table.add_column(column, overflow="fold")
    for name in shipped_studies():
        spec = load_study(name)
        chain = " -> ".join(s.experiment for s in spec.stages)
        table.add_row(name, chain, str(len(spec.seeds)))
    console.print(table)


@app.command()
def version() -> None:
    """Print the hcce version."""
    console.print(f"hcce {__version__}")


@app.command()
@friendly
def bench(
    name: str = typer.Argument("rollout", help=f"which benchmark: {', '.join(BENCHMARKS)}"),
    quick: bool = typer.Option(False, help="tiny sizes, a smoke run"),
    as_json: bool = typer.Option(False, "--json", help="one JSON object (rollout, epoch, peers)"),
    host_devices: int = typer.Option(
        2, min=1, help="XLA:CPU host devices to expose (set before JAX starts)"
    ),
    run: Path = typer.Option(None, "--run", help="epoch: the run whose next epoch to time"),
    chunks: int = typer.Option(
        4,
        min=1,
        help="epoch: how many parts of it to time (a part: the chunks one evaluation call"
        " takes; --quick: one chunk)",
    ),
) -> None:
    """Run a benchmark and print throughput ratios measured side by side (default: the
    closed-loop rollout of the stage-2 model, docs/model.md §9; ``epoch --run DIR``: a run's next
    epoch, the native kernel's group path on and off; ``peers``: the same plastic network in
    Brian2, same trajectory checked)."""
    if name not in BENCHMARKS:
        known = ", ".join(BENCHMARKS)
        raise _fail(f"unknown benchmark {name!r}; choose one of: {known}")
    if as_json and name not in ("rollout", "epoch", "peers"):
        raise _fail("--json is only available for the rollout, epoch and peers benchmarks")
    if (name == "epoch") != (run is not None):
        raise _fail("--run RUN_DIR goes with the epoch benchmark, and it needs one")
    configure_host_devices(host_devices)
    module = importlib.import_module(BENCHMARKS[name])
    if name == "epoch":
        module.run(run, chunks=chunks, quick=quick, console=console, as_json=as_json)
    elif as_json:
        module.run(quick=quick, console=console, as_json=True)
    else:
        module.run(quick=quick, console=console)


# assembly-steps/s of the native kernel on 2 CPU cores, stage-2 model (docs/performance.md):
# the rate validate's wall-time estimate assumes
ESTIMATE_RATE = 200_000


@app.command()
@friendly
def validate(
    experiment: str = typer.Argument(..., help="experiment file or shipped name"),
    sets: list[str] = typer.Option(
        [], "--set", help="KEY=VALUE override of the experiment, value as TOML (repeatable)"
    ),
    resolved: bool = typer.Option(False, help="print the resolved experiment as TOML"),
) -> None:
    """Check an experiment file; print its species tree and the evaluation budget per epoch."""
    from hcce.experiments.runner import check_experiment, resolve_experiment
    from hcce.experiments.summary import epoch_budget, species_tree

    exp = resolve_experiment(experiment, sets)
    check_experiment(exp)  # what hcce run checks before it starts, but the source runs
    if resolved:
        print(exp.text, end="")
        return
    root = species_tree(exp)
    tree = Tree(f"[bold]{root.name}[/] (CG, {root.size}, {root.origin})")

    def add(branch: Tree, node) -> None:
        for child in node.children:
            kind = "CG" if child.kind == "cg" else "PS"
            sub = branch.add(f"{child.name} ({kind}, {child.size}, {child.origin})")
            add(sub, child)

    add(tree, root)
    console.print(f"experiment [bold]{exp.name}[/]: {exp.description}")
    if exp.bases or exp.sets:
        chain = " < ".join([*exp.bases, exp.source, *(f"--set {s}" for s in exp.sets)])
        console.print(f"  resolved from {rich.markup.escape(chain)}", highlight=False)
    console.print(tree)
    budget = epoch_budget(exp)
    for key, value in budget.items():
        console.print(f"  {key.replace('_', ' ')}: {value:,}")
    console.print(f"  tasks: {', '.join(exp.tasks)}; epochs: {exp.epochs}; seed: {exp.seed}")
    minutes = budget["max_assembly_steps"] * exp.epochs / ESTIMATE_RATE / 60
    console.print(f"  estimated wall time: at most ~{minutes:,.0f} min at {ESTIMATE_RATE:,} "
                  "assembly-steps/s (2 cores, native kernel; repeated assemblies make it "
                  "shorter, docs/performance.md)")  # fmt: skip


@app.command()
@friendly
def run(
    experiment: str = typer.Argument(..., help="experiment file or shipped name (e.g. motor)"),
    out: Path = typer.Option(None, help="run directory (default runs/NAME)"),
    seed: int = typer.Option(None, help="override the experiment's seed"),
    epochs: int = typer.Option(None, min=0, help="override the number of epochs"),
    brain: str = typer.Option(None, help="brain step: auto, jax or native (C++ kernel)"),
    source: list[str] = typer.Option(
        [],
        help="NAME=RUN_DIR of a source run, or NAME=CHAMPION: a champion file or shipped name "
        "(repeatable)",
    ),
    resume: bool = typer.Option(False, help="continue an unfinished run in --out"),
    allow_other_build: bool = typer.Option(
        False,
        help="with --resume: go on where the run's epochs ran on another build class or env step",
    ),
    sets: list[str] = typer.Option(
        [], "--set", help="KEY=VALUE override of the experiment, value as TOML (repeatable)"
    ),
    backend: str = typer.Option("local", help="evaluation backend: local or ray"),
    address: str = typer.Option(None, help="ray: auto or HOST:PORT to join (default: start one)"),
    workers: int = typer.Option(None, min=1, help="ray: evaluation actors (default: one per CPU)"),
    gpus_per_worker: float = typer.Option(0.0, min=0.0, help="ray: GPUs per actor (GPU nodes)"),
) -> None:
    """Evolve an experiment, checkpointing every epoch; the champion is chosen at the end."""
    from hcce.experiments.runner import resolve_experiment, run_experiment
    from hcce.progress import EpochProgress

    exp = resolve_experiment(experiment, sets)
    out = out or Path("runs") / exp.name
    n = exp.epochs if epochs is None else epochs
    with EpochProgress(console, exp.name, n) as progress:
        champion = run_experiment(
            exp,  # resolved once, here
            out,
            seed=seed,
            epochs=epochs,
            brain=brain,
            evaluation=backend,
            address=address,
            workers=workers,
            gpus_per_worker=gpus_per_worker,
            sources=_sources(source),
            resume=resume,
            on_epoch=progress.callback(),
            command=" ".join(["hcce", *sys.argv[1:]]),
            allow_other_build=allow_other_build,
            notify=_note,
        )
    console.print(f"run finished: {out} (champion {champion})")


@app.command()
@friendly
def resume(
    run_dir: Path = typer.Argument(..., help="an unfinished run directory"),
    backend: str = typer.Option("local", help="evaluation backend: local or ray"),
    address: str = typer.Option(None, help="ray: auto or HOST:PORT to join (default: start one)"),
    workers: int = typer.Option(None, min=1, help="ray: evaluation actors (default: one per CPU)"),
    gpus_per_worker: float = typer.Option(0.0, min=0.0, help="ray: GPUs per actor (GPU nodes)"),
    source: list[str] = typer.Option(
        [], help="NAME=RUN_DIR: a source run moved since the run started (repeatable)"
    ),
    epochs: int = typer.Option(
        None, min=1, help="run until this many epochs in all (default: the run's own target)"
    ),
    out: Path = typer.Option(
        None, help="continue in this new directory instead (a copy; RUN is left as it is)"
    ),
    allow_other_build: bool = typer.Option(
        False, help="go on where the run's epochs ran on another build class or env step (recorded)"
    ),
    sets: list[str] = typer.Option(
        [], "--set", help="with --out: KEY=VALUE change of the copy's experiment (repeatable)"
    ),
) -> None:
    """Continue a killed run from its last complete epoch (source runs: where it read them).
    With --out, continue a copy of it, finished or not, e.g. for more epochs or, with --set,
    under changed settings (recorded)."""
    from hcce import store
    from hcce.experiments.runner import run_experiment
    from hcce.experiments.spec import experiment_from_text
    from hcce.progress import EpochProgress

    rundir = store.RunDir.open(run_dir)
    rundir.check_config_identity()  # an edited config.toml, before anything starts
    if rundir.status == "finished" and out is None:
        raise HcceError(
            f"{run_dir}: the run is finished; nothing to resume (to go on past it, continue a "
            "copy: --out NEW --epochs N)"
        )
    if sets and out is None:
        raise HcceError(
            f"{run_dir}: --set changes the experiment; continue a copy under it: --out NEW --set"
        )
    if epochs is not None:
        rundir.check_target_epochs(epochs)  # before anything starts or is written
    if out is not None:
        changed = None
        if sets:  # checked in full before the copy is made
            config_file = str(run_dir / "config.toml")
            changed = experiment_from_text(rundir.config_text, config_file, sets=tuple(sets)).text
        store.RunDir.fork(run_dir, out, config_text=changed, changes=tuple(sets))
        done = rundir.latest_checkpoint()
        run_dir, rundir = out, store.RunDir.open(out)
        console.print(f"continuing a copy of the run from epoch {done} in {out}")
    config = run_dir / "config.toml"
    meta = rundir.info.get("meta", {})
    epochs = epochs or int(meta.get("epochs", 0)) or None
    sources = {**meta.get("source_dirs", {}), **_sources(source)}
    done = rundir.latest_checkpoint() or 0
    with EpochProgress(console, rundir.name, epochs or 0, start=done) as progress:
        champion = run_experiment(
            config, run_dir, seed=rundir.seed, epochs=epochs, resume=True, sources=sources,
            evaluation=backend, address=address, workers=workers,
            gpus_per_worker=gpus_per_worker,
            on_epoch=progress.callback(), command=" ".join(["hcce", *sys.argv[1:]]),
            allow_other_build=allow_other_build, notify=_note,
            # a copy under --set is a changed experiment, its env step maybe among the changes
            allow_other_env=allow_other_build or bool(sets),
        )  # fmt: skip
    console.print(f"run finished: {run_dir} (champion {champion})")


@app.command()
@friendly
def replay(
    champion: str = typer.Argument(..., help="run directory, champion file or shipped name"),
    task: str = typer.Option(
        "ss", help="reward strategy: ss, os or any, or per pair, e.g. a reversal os:6,ss:6"
    ),
    lifetimes: int = typer.Option(10, min=1, help="fresh lifetimes to run"),
    seed: int = typer.Option(0, help="seed of the replay lifetimes"),
    lesion: list[str] = typer.Option([], help="silence this agent (repeatable)"),
    brain: str = typer.Option("auto", help="brain step: auto, jax or native (C++ kernel)"),
    trace: Path = typer.Option(None, help="write the per-step record to this .npz"),
    figure: Path = typer.Option(None, help="draw the paper's Fig. 5/6 layout to this file"),
    as_json: bool = typer.Option(False, "--json", help="print the numbers as JSON"),
    trials: int = typer.Option(
        None, min=1, help="trials per lifetime (default: the champion's experiment's T)"
    ),
    sets: list[str] = typer.Option(
        [], "--set", help="KEY=VALUE override of the champion's experiment (e.g. world.trials=6)"
    ),
) -> None:
    """Run fresh lifetimes of a champion and print per-trial correctness and the measures."""
    import numpy as np

    from hcce.brain.measures import BY_NAME
    from hcce.experiments import replay as rp
    from hcce.experiments.criteria import parse_task, replay_numbers
    from hcce.viz.criteria import trial_table

    _writable(trace, "--trace")
    _writable(figure, "--figure")
    if figure:
        _needs_plot("--figure")
    champ = rp.with_sets(rp.load(champion), sets)
    if trials is not None:
        champ = rp.with_trials(champ, trials)
    schedule = parse_task(task)
    rp.check_replay(champ, schedule, tuple(lesion))  # refused before the note below
    if not as_json:
        _note(f"replaying {lifetimes} lifetimes of {champ.source} (the first replay of a model "
              "compiles: up to a minute)")  # fmt: skip
    result = rp.replay(champ, schedule, lifetimes, seed, tuple(lesion), brain, trace=True)
    label = result.task if isinstance(schedule, str) else task  # os:6,ss:6, not os>os>...
    computed = replay_numbers(result)
    numbers = {
        "champion": champ.source,
        "task": label,
        "lesion": list(lesion),
        "lifetimes": lifetimes,
        "trial_success": computed["trial_success"],
        "all_trials_from_third": computed["all_trials_from_third"],
        "measures": computed["measures"],
        "build": result.build,
        "champion_build": rp.champion_build(champ),
    }
    if trace:
        np.savez_compressed(trace, **{k.replace("/", "__"): v for k, v in result.trace.items()})
    if figure:
        from hcce.viz.trials import trial_figure

        trial_figure(result, champ.experiment.world).savefig(figure, dpi=110)
    if as_json:
        print(json.dumps(numbers))
        return
    table = Table(title=f"{champ.source}: {label.upper()} rewards, {lifetimes} lifetimes")
    header, rows = trial_table(result.trial_correct, numbers["trial_success"])
    table.add_column(header[0])
    for head in header[1:]:
        table.add_column(head, justify="center")
    for row in rows:
        table.add_row(*row)
    console.print(table)
    for m, v in numbers["measures"].items():
        meaning = BY_NAME[m].meaning if m in BY_NAME else ""
        console.print(f"  {m}: {v:.4g}" + (f"  ({meaning})" if meaning else ""), highlight=False)
    _print_builds(result.build, numbers["champion_build"])
    for path, what in ((trace, "trace"), (figure, "figure")):
        if path:
            console.print(f"  {what}: {path}")


@app.command()
@friendly
def criteria(
    champion: str = typer.Argument(..., help="run directory, champion file or shipped name"),
    stage: str = typer.Option("auto", help="1, 2 or auto (2 if the model has a reward agent)"),
    lifetimes: int = typer.Option(50, min=1, help="fresh lifetimes per check"),
    seed: int = typer.Option(0, min=0, help="seed the checks' replay seeds derive from"),
    trials: int = typer.Option(
        None, min=2, help="trials per lifetime (default: the champion's experiment's T)"
    ),
    control: str = typer.Option(None, help="a stage-1 champion: add its inborn-answer control"),
    brain: str = typer.Option("auto", help="brain step: auto, jax or native (C++ kernel)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    markdown: Path = typer.Option(None, help="also write the tables as Markdown to this file"),
    strict: bool = typer.Option(False, help="exit 1 unless every criterion passes"),
    sets: list[str] = typer.Option(
        [], "--set", help="KEY=VALUE override of the champion's experiment (e.g. world.trials=6)"
    ),
) -> None:
    """Check a champion against the stage criteria (docs/criteria.md): success over fresh
    lifetimes, working memory, controls, win-stay / lose-shift, reversals."""
    from hcce.experiments import replay as rp
    from hcce.experiments.criteria import criteria as check_criteria
    from hcce.viz.criteria import markdown as to_markdown
    from hcce.viz.criteria import tables

    if stage not in ("1", "2", "auto"):
        raise HcceError(f"--stage {stage!r}: choose 1, 2 or auto")
    _writable(markdown, "--markdown")
    champ = rp.with_sets(rp.load(champion), sets)
    if trials is not None:
        champ = rp.with_trials(champ, trials)
    other = rp.load(control) if control else None
    result = check_criteria(champ, stage, lifetimes, seed, other, brain,
                            on_progress=lambda text: _note(f"checking {text}"))  # fmt: skip
    if markdown:
        from hcce.store.atomic import write_text

        write_text(markdown, to_markdown(result) + "\n")
    if as_json:
        print(json.dumps(result))
    else:
        console.print(f"[bold]{result['champion']}[/]: stage {result['stage']}, "
                      f"{lifetimes} lifetimes per check, T = {result['trials']}")  # fmt: skip
        for title, head, rows in tables(result, compact=True):
            table = Table(title=title)
            for i, column in enumerate(head):  # wrap, never cut a name or a number
                table.add_column(column, no_wrap=i == 0, overflow="fold")
            for row in rows:
                table.add_row(*row)
            console.print(table)
        console.print(f"criteria passed: {result['passed']}; controls as expected: "
                      f"{result['controls_as_expected']}")  # fmt: skip
        _print_builds(result["build"], result["champion_build"])
        if markdown:
            console.print(f"  markdown: {markdown}")
    if strict and result["passed"] is not True:
        raise typer.Exit(1)


@app.command()
@friendly
def demo(out: Path = typer.Option(Path("runs/demo"), help="folder for the three runs")) -> None:
    """Stage 0 at full scale (it learns), stages 1 and 2 at demo size, each seeding the next,
    then the shipped stage-2 champion on fresh lifetimes and the report of the stage-0 run."""
    from hcce.experiments import demo as demos
    from hcce.experiments.criteria import replay_numbers
    from hcce.progress import EpochProgress
    from hcce.viz.report import Shown, write_report
    from hcce.viz.trials import trial_figure

    _writable(out, "--out", directory=True)
    _needs_plot("hcce demo")

    def progress_for(name: str):
        holder = {}

        def on_epoch(state, log):  # one progress line per epoch, no live bar across stages
            holder.setdefault("p", EpochProgress(console, name, 0)).callback()(state, log)

        return on_epoch

    champions = demos.demo(out, progress_for, say=console.print)
    motor_dir = champions["demo-motor"].parent
    first, best, epochs = demos.fitness_rise(motor_dir)
    console.print(f"[bold]demo-motor[/] (stage 0, full scale): best fitness {first:.2f} -> "
                  f"{best:.2f} in {epochs} epochs (every epoch in "
                  f"{motor_dir / 'metrics.sqlite'})", highlight=False)  # fmt: skip
    console.print(demos.DEMO_SIZE, highlight=False)
    console.print(f"shipped stage-2 champion {demos.SHIPPED}, {demos.LIFETIMES} fresh lifetimes "
                  f"per strategy, T = {demos.SHIPPED_TRIALS}:")  # fmt: skip
    figures = []
    shipped = demos.shipped_champion()
    replays = demos.shipped_replays(shipped)
    for task, result in replays.items():
        got = replay_numbers(result)
        per_trial = "  ".join(f"{p:.0%}" for p in got["trial_success"])
        later = f"{got['lifetimes_from_third']}/{got['lifetimes']}"
        console.print(f"  {task.upper()} rewards: trial 1..{len(got['trial_success'])} correct "
                      f"in {per_trial} of lifetimes; every trial from the third on correct in "
                      f"{later}", highlight=False)  # fmt: skip
        path = out / f"{demos.SHIPPED}-{task}.png"
        trial_figure(result, shipped.experiment.world).savefig(path, dpi=110)
        figures.append(path)
    console.print(f"runs in {out}: {', '.join(champions)}")
    console.print(f"figures: {', '.join(map(str, figures))}")
    console.print(f"writing the report of {motor_dir} (replays its champion; the shipped "
                  "champion's replays above go in as they are)")  # fmt: skip
    about = (f"The shipped stage-2 champion {demos.SHIPPED} ({shipped.source}), the same "
             f"{demos.LIFETIMES} fresh lifetimes per strategy as printed by hcce demo, "
             f"T = {demos.SHIPPED_TRIALS}.")  # fmt: skip
    shown = Shown(about, shipped.experiment.world, replays)
    report_path = write_report(motor_dir, shown=shown)
    console.print(f"report: {report_path}")


@app.command()
@friendly
def report(
    run_dir: Path = typer.Argument(..., help="a run directory"),
    out: Path = typer.Option(None, help="the HTML file to write (default RUN/report.html)"),
    lifetimes: int = typer.Option(10, min=1, help="fresh lifetimes per task for the replays"),
    seed: int = typer.Option(0, help="seed of the replay lifetimes"),
    brain: str = typer.Option("auto", help="brain step: auto, jax or native (C++ kernel)"),
    figures: Path = typer.Option(
        None, help="also write the fitness and measure curves as fitness.png, measures.png here"
    ),
) -> None:
    """Write one self-contained HTML report of a run: species, fitness, champion, trials."""
    from hcce.store import RunDir
    from hcce.viz.report import write_report

    RunDir.open(run_dir).close()  # a missing or damaged run is named before anything else
    _writable(out if out is not None else run_dir / "report.html", "--out")
    _writable(figures, "--figures", directory=True)
    _note(f"reading {run_dir} and replaying its champion on {lifetimes} lifetimes per task "
          "(the first replay of a model compiles: up to a minute)")  # fmt: skip
    written: list[Path] = []
    path = write_report(run_dir, out, lifetimes=lifetimes, seed=seed, backend=brain,
                        on_note=_note, figures_dir=figures, on_figure=written.append)  # fmt: skip
    console.print(f"report: {path}")
    if written:
        console.print(f"figures: {', '.join(map(str, written))}")


@app.command()
@friendly
def inspect(
    champion: str = typer.Argument(..., help="run directory, champion file or shipped name"),
) -> None:
    """Print the decoded champion: per agent its synapse sets and neurons, links, species."""
    from hcce.experiments import replay as rp
    from hcce.viz.inspect import inspect_tables

    for table in inspect_tables(rp.load(champion)):
        console.print(table)


study_app = typer.Typer(
    cls=_OneLineUsageErrors,
    no_args_is_help=True,
    help="Studies: a chain of stages over many seeds, success as rates (docs/studies.md).",
)
app.add_typer(study_app, name="study")


@study_app.command("run")
@friendly
def study_run(
    study: str = typer.Argument(..., help="study file or shipped name"),
    out: Path = typer.Option(None, help="study directory (default studies/NAME)"),
    seed: list[int] = typer.Option([], help="run only this seed (repeatable)"),
    stage: list[str] = typer.Option([], help="run only this stage (repeatable)"),
    backend: str = typer.Option("local", help="local (seeds one after another) or ray"),
    address: str = typer.Option(None, help="ray: auto or HOST:PORT to join (default: start one)"),
    cpus_per_seed: int = typer.Option(None, min=1, help="ray: CPUs per seed's task"),
) -> None:
    """Run a study, or go on with it where it stopped: every seed's chain of stages, each
    stopped at its first met check and then tested on held-out lifetimes. With --backend ray
    each seed is one task on the cluster (the study directory on a shared filesystem)."""
    from hcce.experiments.study import load_study, run_study

    spec = load_study(study)
    unknown = sorted(set(seed) - set(spec.seeds)) + sorted(
        set(stage) - {s.name for s in spec.stages}
    )
    if unknown:
        raise HcceError(f"{study}: no seed or stage {unknown[0]!r} in this study")
    out = out or Path("studies") / spec.name
    _writable(out, "--out", directory=True)
    if backend not in ("local", "ray"):
        raise HcceError(f"--backend {backend!r}: choose local or ray")
    extra = {"address": address, "cpus_per_seed": cpus_per_seed} if backend == "ray" else {}
    if backend == "local" and (address or cpus_per_seed):
        raise HcceError("--address and --cpus-per-seed need --backend ray")
    from hcce.experiments.runner import Interrupted

    try:
        run_study(spec, out, seeds=seed or None, stages=stage or None, say=console.print,
                  backend=backend, **extra)  # fmt: skip
    except Interrupted as exc:  # the study goes on by itself (hcce resume would skip its checks)
        picks = [*(f"--seed {s}" for s in seed), *(f"--stage {s}" for s in stage)]
        again = " ".join(["hcce study run", study, "--out", str(out), *picks])
        raise _interrupted(exc, again) from None
    _print_study(spec, out)


@study_app.command("report")
@friendly
def study_report(
    study_dir: Path = typer.Argument(..., help="a study directory"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    csv: Path = typer.Option(None, help="also write one row per seed and stage to this CSV"),
    html: Path = typer.Option(None, help="also write the report, ECDF figure included, here"),
    figure: Path = typer.Option(None, help="also draw the ECDF of evaluations to success here"),
) -> None:
    """Success per seed and stage, and the rates with Wilson 95% intervals."""
    from hcce.experiments.study import collect, load_study_dir

    _writable(csv, "--csv")
    _writable(html, "--html")
    _writable(figure, "--figure")
    if html or figure:
        _needs_plot("--html" if html else "--figure")
    spec = load_study_dir(study_dir)
    data = collect(spec, study_dir)
    if csv is not None:
        import csv as csv_module

        columns = ("seed", "stage", "met", "stopped_by_check", "gave_up_at", "epochs",
                   "evaluations", "check_lifetimes", "best_score", "wall_seconds",
                   "command")  # fmt: skip
        with open(csv, "w", newline="") as f:
            writer = csv_module.writer(f)
            writer.writerow(columns)
            for row in data["results"]:
                writer.writerow([row.get(c) for c in columns])
    if html is not None or figure is not None:
        from hcce.store.atomic import write_text
        from hcce.viz.study import ecdf_figure, study_page

        if html is not None:
            write_text(html, study_page(data))
        if figure is not None:
            ecdf_figure(data).savefig(figure, dpi=110)
    if as_json:
        print(json.dumps(data))
        return
    _print_study(spec, study_dir, data)


@study_app.command("compare")
@friendly
def study_compare(
    study_a: Path = typer.Argument(..., help="a study directory (A)"),
    study_b: Path = typer.Argument(..., help="a study directory of the same stages (B)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Two studies seed by seed: success rates and paired outcomes, the best score so far at
    the last epoch both reached, and the checks both ran, each with an exact sign test."""
    from hcce.experiments.study import load_study_dir
    from hcce.experiments.study_compare import compare

    spec_a, spec_b = load_study_dir(study_a), load_study_dir(study_b)
    data = compare(spec_a, study_a, spec_b, study_b)
    if not data["stages"] or not data["seeds"]:
        raise _fail(f"{study_a} and {study_b} share no stage name and seed: nothing to compare")
    if as_json:
        print(json.dumps(data))
        return
    for stage, got in data["stages"].items():
        table = Table(title=f"{stage}: A = {study_a}, B = {study_b}")
        for column in ("seed", "A", "B", "best so far (A / B, at epoch)", "checks (A / B)"):
            table.add_column(column, overflow="fold")
        for p in got["pairs"]:
            best = (f"{p['best_a']:.4g} / {p['best_b']:.4g} at {p['common_epoch']}"
                    if "common_epoch" in p else "")  # fmt: skip
            checks = "; ".join(
                f"{e}: " + ", ".join(f"{n} {v['a'][n]:.2f}/{v['b'].get(n, float('nan')):.2f}"
                                     for n in v["a"])
                for e, v in p["checks"].items()
            )  # fmt: skip
            table.add_row(str(p["seed"]), f"{p['outcome_a']} ({p['epochs_a']} epochs)",
                          f"{p['outcome_b']} ({p['epochs_b']} epochs)", best, checks)  # fmt: skip
        console.print(table)
        for side in ("a", "b"):
            rate = got["rates"][side]
            low, high = rate["wilson95"]
            console.print(f"  {side.upper()}: {rate['met']}/{rate['runs']} met "
                          f"(Wilson 95% {low:.0%}-{high:.0%})")  # fmt: skip
        s, g = got["success"], got["progress"]
        console.print(
            f"  ended on both: both met {s['both']}, only A {s['a_only']}, only B "
            f"{s['b_only']}, neither {s['neither']} (sign test p = {s['sign_test_p']:.2g})",
            highlight=False,
        )
        console.print(
            f"  best so far at the last common epoch: A higher {g['a']}, B higher {g['b']}, "
            f"equal {g['equal']} (sign test p = {g['sign_test_p']:.2g})",
            highlight=False,
        )


def _print_study(spec, study_dir: Path, data: dict | None = None) -> None:
    from hcce.experiments.study import collect, met_label

    data = data or collect(spec, study_dir)
    table = Table(title=f"study {spec.name}: {len(spec.seeds)} seeds")
    for column in ("seed", "stage", "met", "epochs", "evaluations", "test"):
        table.add_column(column, overflow="fold")
    for row in data["results"]:
        test = ", ".join(f"{c['name']} {c['value']:.3g}" for c in row["test"]["checks"]
                         if c["value"] is not None)  # fmt: skip
        table.add_row(str(row["seed"]), row["stage"], met_label(row),
                      str(row["epochs"]), f"{row['evaluations']:,}", test)  # fmt: skip
    console.print(table)
    for name, rate in data["rates"].items():
        low, high = rate["wilson95"]
        console.print(f"  {name}: {rate['met']}/{rate['runs']} met "
                      f"(Wilson 95% {low:.0%}-{high:.0%})")  # fmt: skip


def host_devices_asked(argv: list[str], default: int = 2) -> int:
    """The ``--host-devices N`` of a command line (``hcce bench``), else ``default``: XLA reads
    it once, when JAX is first imported, so :func:`main` sets it before any command runs. A
    malformed value is left to the option's own check."""
    for i, arg in enumerate(argv):
        value = None
        if arg == "--host-devices" and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith("--host-devices="):
            value = arg.split("=", 1)[1]
        if value is not None:
            return int(value) if value.isdigit() and int(value) >= 1 else default
    return default


def main() -> None:
    configure_host_devices(host_devices_asked(sys.argv[1:]))
    configure_cli_compilation_cache()
    app()


if __name__ == "__main__":
    main()
