"""Running an experiment end to end: sources, engine, evaluator, run directory, the epoch loop
(:mod:`hcce.experiments.loop`: ask, evaluate, tell, persist), champion by re-evaluation
(docs/model.md §6–§8).

Source runs named in an experiment (``seed = { run = "motor" }``, ``from = "wm-ss"``) are run
directories: given explicitly (``sources={"motor": PATH}``), else the sibling directory of that
name next to the output directory (so ``runs/demo/wm-ss`` finds ``runs/demo/motor``). A source
may also be a champion alone (a champion file, or a shipped champion's name such as ``wm-ss``):
each of its species is then a population of one, the champion's individual, so a frozen species
is that individual and a seeded one starts as copies of it (``hcce run redesign-pm-t12
--source wm-ss=wm-ss`` on a fresh install, without re-running stage 1).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hcce import coevo, parallel, store
from hcce.brain import build_class as builds
from hcce.brain.backend import resolve_backend
from hcce.brain.model import model_to_dict
from hcce.experiments import compose
from hcce.experiments.build import Source, build_species, engine_config
from hcce.experiments.evaluator import (
    Evaluator,
    backend_evaluator,
    distinct_networks,
    env_step_of,
    measure_names,
)
from hcce.experiments.loop import OnEpoch, evolve
from hcce.experiments.replay import load
from hcce.experiments.spec import (
    Experiment,
    ExperimentError,
    experiment_from_resolved,
)


def builtin_experiments() -> list[str]:
    return compose.builtin_names()


def resolve_experiment(name_or_path: str | Path, sets: Sequence[str] = ()) -> Experiment:
    """A path to an experiment file, or the name of a shipped one (``hcce run motor``,
    ``shipped:motor``), with its bases and the ``sets`` overrides applied."""
    text = str(name_or_path)
    path = Path(text)
    # A directory (a run named like its experiment: runs/wm-ss) is not an experiment file.
    is_file = path.is_file()
    shipped = text.removeprefix("shipped:")
    plain_name = not text.startswith("shipped:") and not compose.is_path(text)
    if plain_name and is_file and shipped in compose.builtin_names():
        raise ExperimentError(
            f"{text!r} is both the file ./{text} and a shipped experiment: name the file "
            f"as ./{text} or the shipped one as shipped:{text}"
        )
    if text.startswith("shipped:") or not (compose.is_path(text) or is_file):
        resolved = compose.resolve(f"shipped:{shipped}", sets)
        source = f"shipped:{shipped}"
    else:
        resolved = compose.resolve(text if compose.is_path(text) else f"./{text}", sets)
        source = str(path)
    return experiment_from_resolved(resolved, source)


def source_runs(exp: Experiment) -> set[str]:
    return {d.seed_run or d.from_run for d in exp.species if d.seed_run or d.from_run}


def source_location(given: str | Path) -> str:
    """Where a source is read from, as recorded in the run for ``hcce resume``: an existing
    path made absolute, else a shipped champion's name as ``shipped:NAME``."""
    text = str(given)
    if text.startswith(store.SHIPPED):
        return text
    if not Path(text).exists() and text in store.shipped_champions():
        return store.SHIPPED + text
    return str(Path(text).resolve())  # a missing path: load_source names it


def load_source(name: str, where: str | Path) -> Source:
    """An earlier run's final populations and champion, or a champion alone (a champion file
    or ``shipped:NAME``), from a location as :func:`source_location` gives it."""
    path = Path(where)
    if str(where).startswith(store.SHIPPED) or path.is_file():
        return champion_source(name, where)
    if not path.is_dir():
        shipped = ", ".join(store.shipped_champions()) or "none"
        raise ExperimentError(
            f"source run {name!r}: no run directory or champion file at {path} "
            f"(shipped champions: {shipped})"
        )
    run = store.RunDir.open(path)
    latest = run.load_latest()
    if latest is None:
        raise ExperimentError(f"source run {name!r} ({path}) has no checkpoint")
    arrays = latest.arrays
    members = {s["name"]: tuple(s["members"]) for s in latest.meta["species"] if s["members"]}
    pops = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("population/")}
    fitness = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("fitness/")}
    champion = None
    if run.champion_path.exists():
        champion = load(path, f"seed source {name!r}").every_genome
    return Source(name=name, populations=pops, fitness=fitness, members=members, champion=champion)


def champion_source(name: str, champion: str | Path) -> Source:
    """A champion as a source: every species a population of one (its individual), a CG's ID
    genes pointing at row 0 of each member; the CG members from the champion's experiment."""
    champ = load(champion, f"name the CG members of source {name!r}")
    members = {d.name: tuple(d.members) for d in champ.experiment.species if d.kind == "cg"}
    genomes = champ.every_genome
    pops = {s: (np.zeros_like(g) if s in members else g)[None] for s, g in genomes.items()}
    return Source(name=name, populations=pops, fitness={}, members=members, champion=genomes)


def source_dirs(exp: Experiment, out: Path, given: Mapping[str, str | Path]) -> dict[str, str]:
    """Where each source is read from (:func:`source_location`): given, else the sibling of
    ``out`` named after it."""
    return {
        name: source_location(given.get(name, out.parent / name))
        for name in sorted(source_runs(exp))
    }


def resolve_sources(exp: Experiment, out: Path, given: Mapping[str, str | Path]) -> dict:
    return {name: load_source(name, path) for name, path in source_dirs(exp, out, given).items()}


@dataclass(frozen=True)
class Setup:
    experiment: Experiment
    engine: coevo.Engine
    evaluator: Evaluator
    backend: str


def check_experiment(exp: Experiment) -> coevo.Engine:
    """The checks of :func:`prepare` that need no source run and compile nothing (``hcce
    validate``): the hierarchy, sizes, operators, fitness and secondary expressions against
    the measures the evaluator gives. Seeded and frozen species are taken as random here."""
    plain = dataclasses.replace(
        exp,
        species=tuple(
            dataclasses.replace(d, seed_run=None, frozen=None, from_run=None, size=d.size or 1)
            for d in exp.species
        ),
    )
    try:
        return coevo.make_engine(
            build_species(plain, {}), engine_config(plain, measure_names(plain))
        )
    except coevo.CoevoError as exc:
        raise ExperimentError(f"{exp.source}: {exc}") from None


def build_engine(
    exp: Experiment, sources: Mapping[str, Source], chunk: int | None = None
) -> coevo.Engine:
    """The coevo engine of ``exp`` with its sources; ``chunk``: assemblies per evaluation
    call (default the experiment's ``chunk_size``; the evaluating device's, once known:
    :meth:`Evaluator.chunk_size`)."""
    try:
        return coevo.make_engine(
            build_species(exp, sources), engine_config(exp, measure_names(exp), chunk)
        )
    except coevo.CoevoError as exc:
        raise ExperimentError(f"{exp.source}: {exc}") from None


def with_chunk(engine: coevo.Engine, chunk: int) -> coevo.Engine:
    """The same engine evaluating ``chunk`` assemblies per call."""
    if engine.config.chunk_size == chunk:
        return engine
    return coevo.Engine(engine.hierarchy, dataclasses.replace(engine.config, chunk_size=chunk))


def prepare(exp: Experiment, sources: Mapping[str, Source], brain: str | None = None) -> Setup:
    """Engine and in-process evaluator of ``exp`` (tests, benchmarks; a run gets its
    evaluator from its backend); ``brain``: the brain step (auto, jax, native; default the
    experiment's ``[evaluation] backend``)."""
    name = resolve_backend(brain or exp.evaluation.backend)
    evaluator = Evaluator(exp, name, lifetimes=exp.evaluation.lifetimes)
    return Setup(exp, build_engine(exp, sources, evaluator.chunk_size()), evaluator, name)


Stop = Callable[[coevo.EcoState, coevo.Engine, Callable], bool]


class Interrupted(KeyboardInterrupt):
    """The user stopped a run (Ctrl-C): ``out`` keeps its ``epochs`` complete epochs and is
    marked interrupted in its run.json. Still a KeyboardInterrupt for whoever catches one."""

    def __init__(self, out: Path, epochs: int) -> None:
        super().__init__(f"{out}: interrupted; its {epochs} complete epochs are kept")
        self.out, self.epochs = out, epochs


class OtherBuild(ExperimentError):
    """A run would resume on another build class than its epochs ran on."""


def resume_build(
    out: Path,
    current: dict,
    env: str,
    allow_other_build: bool,
    notify: Callable[[str], None],
    allow_other_env: bool = False,
) -> dict:
    """What a resume of the run in ``out`` records of its build class and env step (``{}``
    for a fresh start). Refuses another class than the run's latest epochs ran on unless
    ``allow_other_build``, and another step outside the brain (``env``: ``xla`` or
    ``native``) unless ``allow_other_env``: from there its numbers are no longer those of an
    uninterrupted run. A run that records no build (an older format) goes on, saying so."""
    if not store.RunDir.exists(out):
        return {}
    run = store.RunDir.open(out)
    was = store.latest_env(run.info)
    env_diff = [f"env step: {was} -> {env}"] if was != env else []
    if env_diff and not allow_other_env:
        raise OtherBuild(
            f"{out}: its epochs ran on another env step ({env_diff[0]}); from here its "
            "numbers would not be an uninterrupted run's"
        )
    recorded = run.build
    if recorded is None:
        notify(f"{out}: {builds.UNKNOWN} (its epochs so far record none); going on with "
               f"{builds.describe(current)}")  # fmt: skip
        changed = ["unknown -> this build", *env_diff]
        return {"build": current, "env": env, "build_changed": changed}
    build_diff = builds.differences(recorded, current)
    if build_diff and not allow_other_build:
        raise OtherBuild(
            f"{out}: its epochs ran on another build class ({'; '.join(build_diff)}); from "
            "here its numbers would not be an uninterrupted run's"
        )
    diff = build_diff + env_diff
    if diff:
        notify(f"{out}: going on on another build class or env step ({'; '.join(diff)}), "
               "as allowed; recorded in run.json")  # fmt: skip
    return {"build": current, "env": env, "build_changed": diff or None}


def run_experiment(
    name_or_path: str | Path | Experiment,
    out: str | Path,
    *,
    seed: int | None = None,
    epochs: int | None = None,
    brain: str | None = None,
    evaluation: str = "local",
    address: str | None = None,
    workers: int | None = None,
    gpus_per_worker: float = 0.0,
    sources: Mapping[str, str | Path] | None = None,
    resume: bool = False,
    on_epoch: OnEpoch | None = None,
    command: str = "",
    allow_other_build: bool = False,
    allow_other_env: bool | None = None,
    notify: Callable[[str], None] = lambda text: None,
    sets: Sequence[str] = (),
    stop: Stop | None = None,
    keep: store.KeepPolicy | None = None,
) -> Path:
    """Run (or resume) an experiment into ``out``; returns the champion file.

    ``name_or_path``: an experiment file or shipped name (resolved here with ``sets``), or an
    experiment already resolved (``sets`` then applied already, so none may be given).
    ``brain``: the brain step (auto, jax, native); ``evaluation``: where assemblies are
    evaluated (``local`` or ``ray``, :mod:`hcce.parallel`; ``address``, ``workers`` and
    ``gpus_per_worker`` for ``ray``). The backend starts (and is checked) before anything
    is written. A resume on another build class than the run's is refused unless
    ``allow_other_build``, on another env step unless ``allow_other_env`` (default: as
    ``allow_other_build``; :func:`resume_build`); ``notify`` hears what the run says;
    ``sets``: ``KEY=VALUE`` overrides of the experiment (:mod:`hcce.experiments.compose`);
    ``stop(state, engine, evaluate)``: asked before each epoch whether to stop early (a
    study's success check), then the champion is chosen as at the end; ``keep``: which
    checkpoints survive (default all)."""
    if isinstance(name_or_path, Experiment):
        if sets:
            raise ExperimentError("run_experiment: an experiment already resolved takes no sets")
        exp = name_or_path
    else:
        exp = resolve_experiment(name_or_path, sets)
    out = Path(out)
    seed = exp.seed if seed is None else seed
    # a finished, busy or foreign output directory is refused before any work
    store.RunDir.check_target(out, exp.text, seed, resume=resume)
    loaded = resolve_sources(exp, out, sources or {})
    engine = build_engine(exp, loaded)  # a bad hierarchy is named before any backend starts
    # Which species each source run holds: tells a seeded CG's new members from seeded ones.
    present = {name: sorted(src.populations) for name, src in loaded.items()}
    n_epochs = exp.epochs if epochs is None else epochs
    meta = {
        "command": command,
        "epochs": n_epochs,
        "bases": list(exp.bases),  # what the experiment extends, the first base first
        "sets": list(exp.sets),  # and the overrides applied on top
        "sources": sorted(source_runs(exp)),
        # where they were read from, so `hcce resume` finds them again
        "source_dirs": source_dirs(exp, out, sources or {}),
        "source_species": present,
    }
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        evaluate = stack.enter_context(
            parallel.make_backend(
                evaluation,
                exp,
                brain or exp.evaluation.backend,  # "auto" is resolved where evaluation runs
                factory=backend_evaluator,
                address=address,
                workers=workers,
                gpus_per_worker=gpus_per_worker,
                on_start=notify,
            )
        )
        described = evaluate.describe()
        engine = with_chunk(engine, evaluate.chunk_size)  # the evaluating device's shape
        env = env_step_of(exp, evaluate.brain)
        record = (
            resume_build(
                out, described["build"], env, allow_other_build, notify,
                allow_other_build if allow_other_env is None else allow_other_env,
            )
            if resume else {}
        )  # fmt: skip
        run = stack.enter_context(
            store.RunDir.create(
                out, exp.text, exp.name, seed=seed, resume=resume, meta=meta,
                backend={"brain": evaluate.brain, "env": env,
                         "platform": platform.machine(), "jax": _jax_info(), **described},
                resume_record=record,
                keep=keep,
            )
        )  # fmt: skip
        if resume and (run.info.get("meta") or {}).get("epochs") != n_epochs:
            run.set_target_epochs(n_epochs)  # a resume that extends (or sets) the target
        halt = None if stop is None else (lambda st: stop(st, engine, evaluate))
        try:
            state, _ = evolve(
                engine, evaluate, n_epochs, run=run, on_epoch=on_epoch, stop=halt,
                distinct=functools.partial(distinct_networks, exp.model),
            )  # fmt: skip
        except KeyboardInterrupt:
            run.mark_interrupted()
            raise Interrupted(out, run.latest_checkpoint() or 0) from None
        champion = coevo.select_champion(engine, state, evaluate)
        path = store.save_coevo_champion(
            run,
            champion,
            model_to_dict(exp.model),
            meta={
                "experiment_text": exp.text,
                "backend": evaluate.brain,
                "build": described["build"],
                "source_species": present,
            },
        )
        run.finish(
            {
                "epochs": state.epoch,
                "best_score": state.best_score,
                "champion_score": champion.score,
                "wall_seconds": time.perf_counter() - start,
            }
        )
    return path


def _jax_info() -> dict:
    import jax

    return {"version": jax.__version__, "devices": [str(d) for d in jax.devices()]}
