"""Studies: a chain of stages run from scratch over many seeds, each stage stopped at success
and then tested on lifetimes nothing else used; results as rates over seeds (docs/studies.md).

A study file (TOML)::

    format_version = 1
    name = "stage1-from-motor"
    seeds = [1, 2, 3, 4, 5]
    [check]                       # the stop-at-success check during a run
    every = 10                    # epochs between checks
    lifetimes = 20                # fresh lifetimes per task and check
    [test]                        # the reported result, once the run stops
    lifetimes = 50
    [[stage]]
    name = "wm-ss"
    experiment = "wm-ss"          # shipped name or file (extends and set = [...] apply)
    sources = { motor = "shipped:motor" }   # or "stage:NAME": the same seed's earlier stage,
                                  # or a location, {seed} filled in: other/seed-{seed}/wm-ss
    criterion = 1                 # 0 motor, 1 working memory, 2 learning from reward
    epochs = 80                   # the budget
    stop = true                   # false: spend the whole budget, no checks
    gate = true                   # false: the next stage runs even if this one is unmet
    require = ["drives_without_wm"]   # controls that must pass too (criterion 1: this one)
    give_up = { epoch = 20, below = 0.005 }  # from epoch 20 on, a run whose best score so
                                  # far is below 0.005 stops: a recorded failure, tested as any
    wm_at_least = 0.25            # criterion 1: the champion's mean E_wm at least this too

Key streams. A run's epochs and champion selection use its own keys (docs/coevo.md). A check
at epoch E of seed S replays on seeds derived from ``CHECK_BASE + 1000 S + E``, the test on
seeds derived from ``TEST_BASE + S``: three disjoint streams, so stopping is a choice made on
one and the reported success is measured on another.

On disk, ``STUDY/study.toml`` (the study as run), and per seed and stage ``seed-S/STAGE/`` (a
run directory keeping its last checkpoint) with ``seed-S/STAGE.checks.json`` (every check so
far) and ``seed-S/STAGE.json`` (the stage's result, written last). Running the study again
goes on where it stopped: a finished stage is skipped, an unfinished run resumed.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hcce import store
from hcce.brain.model import where
from hcce.experiments import replay as rp
from hcce.experiments.criteria import REQUIRABLE, Thresholds, success_checks
from hcce.experiments.spec import Experiment, ExperimentError
from hcce.store import atomic

FORMAT = "hcce.study"
CHECK_BASE, TEST_BASE = 1_000_000, 2_000_000
MAX_EPOCHS = 999  # check seeds of one seed stay below the next seed's
STUDY_KEYS = {"format_version", "name", "description", "seeds", "check", "test", "stage"}
STAGE_KEYS = {
    "name", "experiment", "set", "sources", "criterion", "epochs", "trials", "stop", "gate",
    "require", "give_up", "wm_at_least",
}  # fmt: skip
RESULT_VERSION = 1


@dataclass(frozen=True)
class Stage:
    name: str
    experiment: str
    sets: tuple[str, ...] = ()
    sources: dict[str, str] = field(default_factory=dict)  # source name -> location/stage:X
    criterion: int = 1
    epochs: int = 80
    trials: int | None = None  # lifetime length of checks and test (stage 2: 6, the paper's)
    stop: bool = True  # stop at the first check met; False: spend the whole budget, no checks
    gate: bool = True  # an unmet stage ends its seed's chain; False: the next stage runs anyway
    require: tuple[str, ...] = ()  # controls that must pass besides the criterion
    # (epoch, below): from that epoch on, a run whose best score so far (the top level's
    # score of each epoch's best assembly) is below ``below`` stops unmet
    give_up: tuple[int, float] | None = None
    wm_at_least: float = 0.0  # criterion 1: a bound on the champion's mean E_wm (0: none)


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    seeds: tuple[int, ...]
    stages: tuple[Stage, ...]
    check_every: int = 10
    check_lifetimes: int = 20
    test_lifetimes: int = 50
    source: str = "<study>"
    text: str = ""


def _int(value, label: str, at: str, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ExperimentError(f"{at}: {label} must be an integer >= {low}, got {value!r}")
    return value


def _give_up(value, at: str) -> tuple[int, float] | None:
    if value is None:
        return None
    if (
        not isinstance(value, dict)
        or set(value) != {"epoch", "below"}
        or isinstance(value["below"], bool)
        or not isinstance(value["below"], int | float)
        or not 0 < value["below"] <= 1
    ):
        raise ExperimentError(
            f"{at}: give_up must be {{ epoch = E, below = X }} with 0 < X <= 1, got {value!r}"
        )
    return _int(value["epoch"], "give_up epoch", at, 1), float(value["below"])


def study_from_text(text: str, source: str = "<study>") -> Study:
    """Parse and check a study file; errors name the file and line."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(" ".join(f"{source}: malformed TOML: {exc}".split())) from None
    at = lambda needle: where(source, text, needle)  # noqa: E731
    for key in data:
        if key not in STUDY_KEYS:
            raise ExperimentError(f"{at(key)}: unknown study key {key!r}")
    seeds = data.get("seeds")
    if not isinstance(seeds, list) or not seeds or len(set(map(str, seeds))) != len(seeds):
        raise ExperimentError(f"{at('seeds')}: seeds must be a list of distinct integers")
    seeds = tuple(_int(s, "a seed", at("seeds")) for s in seeds)
    check, test = data.get("check", {}), data.get("test", {})
    if set(check) - {"every", "lifetimes"} or set(test) - {"lifetimes"}:
        raise ExperimentError(f"{at('[check]')}: [check] takes every, lifetimes; [test] lifetimes")
    stages = []
    for entry in data.get("stage", []):
        name = entry.get("name")
        where_ = at(f'"{name}"') if isinstance(name, str) else at("[[stage]]")
        unknown = sorted(set(entry) - STAGE_KEYS)
        if unknown:
            raise ExperimentError(f"{where_}: stage: unknown key {unknown[0]!r}")
        if not isinstance(name, str) or not isinstance(entry.get("experiment"), str):
            raise ExperimentError(f"{where_}: a stage needs a name and an experiment")
        sources = entry.get("sources", {})
        earlier = {s.name for s in stages}
        for src, loc in sources.items():
            if not isinstance(loc, str):
                raise ExperimentError(f"{where_}: source {src!r} must be a location string")
            if loc.startswith("stage:") and loc[6:] not in earlier:
                raise ExperimentError(f"{where_}: source {src!r}: no earlier stage {loc[6:]!r}")
            unfilled = loc.replace("{seed}", "")
            if "{" in unfilled or "}" in unfilled:
                raise ExperimentError(
                    f"{where_}: source {src!r}: the only placeholder a location takes is {{seed}}"
                )
        criterion = _int(entry.get("criterion", 1), "criterion", where_)
        if criterion > 2:
            raise ExperimentError(f"{where_}: criterion must be 0, 1 or 2, got {criterion}")
        trials = entry.get("trials", 6 if criterion == 2 else None)
        stop, gate = entry.get("stop", True), entry.get("gate", True)
        for label, value in (("stop", stop), ("gate", gate)):
            if not isinstance(value, bool):
                raise ExperimentError(f"{where_}: {label} must be true or false, got {value!r}")
        require = entry.get("require", [])
        allowed = REQUIRABLE.get(criterion, ())
        if not isinstance(require, list) or any(r not in allowed for r in require):
            raise ExperimentError(
                f"{where_}: require must be a list of {list(allowed) or 'nothing'} "
                f"for criterion {criterion}, got {require!r}"
            )
        give_up = _give_up(entry.get("give_up"), where_)
        wm_at_least = entry.get("wm_at_least", 0.0)
        if (
            isinstance(wm_at_least, bool)
            or not isinstance(wm_at_least, int | float)
            or not (0 <= wm_at_least < 1)
        ):
            raise ExperimentError(
                f"{where_}: wm_at_least must be a number in [0, 1), got {wm_at_least!r}"
            )
        if wm_at_least and criterion != 1:
            raise ExperimentError(
                f"{where_}: wm_at_least bounds criterion 1's E_wm, not {criterion}'s"
            )
        stages.append(
            Stage(
                name=name,
                experiment=entry["experiment"],
                sets=tuple(entry.get("set", ())),
                sources=dict(sources),
                criterion=criterion,
                epochs=_int(entry.get("epochs", 80), "epochs", where_, 1),
                trials=None if trials is None else _int(trials, "trials", where_, 1),
                stop=stop,
                gate=gate,
                require=tuple(require),
                give_up=give_up,
                wm_at_least=float(wm_at_least),
            )
        )
        if stages[-1].epochs > MAX_EPOCHS:
            raise ExperimentError(f"{where_}: at most {MAX_EPOCHS} epochs a stage")
    if not stages:
        raise ExperimentError(f"{source}: a study needs at least one [[stage]]")
    return Study(
        name=data.get("name", Path(source).stem),
        description=data.get("description", ""),
        seeds=seeds,
        stages=tuple(stages),
        check_every=_int(check.get("every", 10), "check every", at("every"), 1),
        check_lifetimes=_int(check.get("lifetimes", 20), "check lifetimes", at("[check]"), 1),
        test_lifetimes=_int(test.get("lifetimes", 50), "test lifetimes", at("[test]"), 1),
        source=source,
        text=text,
    )


def load_study_dir(study_dir: str | Path) -> Study:
    """The study a study directory holds (its study.toml, as it was run)."""
    marker = Path(study_dir) / "study.toml"
    if not marker.is_file():
        raise ExperimentError(f"{study_dir}: not a study directory (no study.toml)")
    return study_from_text(marker.read_text(encoding="utf-8"), str(marker))


def load_study(name_or_path: str | Path) -> Study:
    """A study file, or the name of a shipped one (``hcce/experiments/studies/NAME.toml``)."""
    from importlib import resources

    path = Path(name_or_path)
    if path.is_file():
        return study_from_text(path.read_text(encoding="utf-8"), str(path))
    shipped = resources.files(__package__) / "studies" / f"{name_or_path}.toml"
    if shipped.is_file():
        return study_from_text(shipped.read_text(encoding="utf-8"), f"shipped:{name_or_path}")
    raise ExperimentError(f"{name_or_path}: no study file or shipped study of that name")


def shipped_studies() -> list[str]:
    """Names of the studies shipped in the package."""
    from importlib import resources

    folder = resources.files(__package__) / "studies"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


# ---- seeds of the key streams ---------------------------------------------------------------
def check_seed(seed: int, epoch: int) -> int:
    return CHECK_BASE + 1000 * seed + epoch


def test_seed(seed: int) -> int:
    return TEST_BASE + seed


# ---- running -------------------------------------------------------------------------------
def read_json(path: Path):
    """A study's JSON file (a stage result, its checks), None where it is not written yet; a
    damaged one is named (ExperimentError), not a traceback."""
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExperimentError(f"{path}: damaged study file, not JSON ({exc})") from None


def _champion_of(exp, engine, state, evaluate, source: str) -> rp.Champion:
    from hcce import coevo

    return rp.champion_of(exp, coevo.select_champion(engine, state, evaluate).genomes, source)


def _judge(champion: rp.Champion, stage: Stage, lifetimes: int, seed: int) -> dict:
    if stage.trials is not None:
        champion = rp.with_trials(champion, stage.trials)
    thresholds = Thresholds(wm_at_least=stage.wm_at_least)
    checks = success_checks(
        champion, stage.criterion, lifetimes, seed, thresholds=thresholds, require=stage.require
    )
    return {"met": all(c["passed"] for c in checks), "checks": checks}


def _best_of(scores) -> float:
    """The best of a run's per-epoch best scores (0 before its first epoch)."""
    scores = np.asarray(scores, float)
    scores = scores[np.isfinite(scores)]
    return float(scores.max()) if scores.size else 0.0


def _best_so_far(run_dir: Path) -> float:
    """:func:`_best_of` the scores a run has recorded so far."""
    return _best_of(store.RunDir.open(run_dir).metrics().epochs()["best_score"])


def _stage_sources(study_dir: Path, seed: int, stage: Stage) -> dict[str, str]:
    """Where each source of a seed's stage is: its earlier stage's run, or the location with
    ``{seed}`` filled in (a study building on another study's runs, seed by seed)."""
    out = {}
    for name, loc in stage.sources.items():
        if loc.startswith("stage:"):
            out[name] = str(study_dir / f"seed-{seed}" / loc[6:])
        else:
            out[name] = loc.replace("{seed}", str(seed))
    return out


def _carried_env(ran: str, was: str, exp: Experiment, brain: str, source: str):
    """The text a run began with, where it differs from ``exp`` in ``[evaluation] env`` alone
    and still resolves to the step ``was`` the run ran (None otherwise)."""
    from hcce.experiments.evaluator import env_step_of
    from hcce.experiments.spec import experiment_from_text

    if not store.same_config(ran, exp.text, ignore=("description", "evaluation.env")):
        return None
    carried = experiment_from_text(ran, source)
    return carried if env_step_of(carried, brain) == was else None


def _stage_experiment(
    study_dir: Path, seed: int, stage: Stage, exp: Experiment, say=print
) -> Experiment:
    """The experiment a seed's stage runs. The study's seeds are draws of one pipeline, so a
    stage that now resolves to another experiment than its other seeds ran (its file, a base
    it extends or a shipped file edited since: their config.toml is the resolved text they
    began with; the description may change) is refused, and so is another env step (their
    run.json records the step they ran). One change is carried over instead: where the
    experiment now names another env step (a shipped file changed) and the stage's own
    ``set`` names none, the stage runs the text its runs began with, under the step they ran,
    for a new seed and a resume alike: a study begun under the XLA step goes on under it."""
    from hcce.brain.backend import resolve_backend
    from hcce.experiments.evaluator import env_step_of

    brain = resolve_backend(exp.evaluation.backend)
    env = env_step_of(exp, brain)
    sets_env = any(s.split("=", 1)[0].strip() == "evaluation.env" for s in stage.sets)
    own = study_dir / f"seed-{seed}" / stage.name
    if store.RunDir.exists(own):
        runs = [own]  # a begun run: its own resume checks its config and env step
    else:
        found = sorted(study_dir.glob(f"seed-*/{stage.name}/config.toml"))
        runs = [p.parent for p in found if p.parent != own]
    for path in runs:
        name = path.parent.name
        try:
            run = store.RunDir.open(path)
            ran, was = run.config_text, store.latest_env(run.info)
        except store.StoreError:
            continue  # not a run this check can read: its own resume names what is wrong
        same = store.same_config(ran, exp.text, ignore=("description",))
        carried = None if same or sets_env else _carried_env(ran, was, exp, brain, str(path))
        if carried is not None:
            if env != was:
                say(f"seed {seed} {stage.name}: goes on under the env step {was!r} the study "
                    f"began with ({name}; the experiment now names {env!r})")  # fmt: skip
            exp, env, same = carried, was, True
        if path == own:
            break
        if not same:
            raise ExperimentError(
                f"{study_dir}: stage {stage.name!r} now resolves to another experiment than "
                f"{name} ran ({path / 'config.toml'}); go on with the code it began with, or "
                "start the study in a new directory"
            )
        if was != env:
            raise ExperimentError(
                f"{study_dir}: stage {stage.name!r} would run under the env step {env!r}, "
                f"{name} ran under {was!r}; go on with the code it began with, or start the "
                "study in a new directory"
            )
    return exp


def run_stage(study: Study, study_dir: Path, seed: int, stage: Stage, say=print) -> dict:
    """One seed's stage: run (or resume) it with a success check every ``check_every``
    epochs, stop at the first check met, then test the champion on the test stream."""
    from hcce.experiments.runner import OtherBuild, resolve_experiment, run_experiment

    base = study_dir / f"seed-{seed}"
    out, result_path = base / stage.name, base / f"{stage.name}.json"
    done = read_json(result_path)
    if done is not None:
        return done
    checks_path = base / f"{stage.name}.checks.json"
    checks = {int(k): v for k, v in (read_json(checks_path) or {}).items()}
    named = resolve_experiment(stage.experiment, stage.sets)
    exp = _stage_experiment(study_dir, seed, stage, named, say)
    # the stage's file and sets, or the text its runs began with where the env step is carried
    what = (stage.experiment, stage.sets) if exp is named else (exp, ())
    start = time.perf_counter()

    def stop(state, engine, evaluate) -> bool:
        return met(state, engine, evaluate) or hopeless(state.epoch)

    def hopeless(epoch: int) -> bool:
        if stage.give_up is None or epoch < stage.give_up[0]:
            return False
        best = _best_so_far(out)
        if best < stage.give_up[1]:
            say(f"seed {seed} {stage.name} epoch {epoch}: best score so far {best:.3g} "
                f"below {stage.give_up[1]:g}: given up")  # fmt: skip
            return True
        return False

    def met(state, engine, evaluate) -> bool:
        if not stage.stop or state.epoch == 0 or state.epoch % study.check_every:
            return False
        if state.epoch not in checks:  # a resumed run asks again where it stopped
            champ = _champion_of(exp, engine, state, evaluate, f"{out} epoch {state.epoch}")
            judged = _judge(champ, stage, study.check_lifetimes, check_seed(seed, state.epoch))
            checks[state.epoch] = judged
            atomic.write_json(checks_path, {str(k): v for k, v in sorted(checks.items())})
            say(f"seed {seed} {stage.name} epoch {state.epoch}: check "
                f"{'met' if judged['met'] else 'not met'}")  # fmt: skip
        return bool(checks[state.epoch]["met"])

    base.mkdir(parents=True, exist_ok=True)
    started = store.RunDir.exists(out)
    # a run finished but untested (killed between the two): only the test is left
    if not (started and store.RunDir.open(out).status == "finished"):
        try:
            run_experiment(
                what[0], out, seed=seed, epochs=stage.epochs, resume=started,
                sources=_stage_sources(study_dir, seed, stage), sets=what[1], stop=stop,
                keep=store.KeepPolicy(last=1), notify=say,
                # a study goes on on another machine (recorded in run.json), never under
                # another env step: that is another pipeline
                allow_other_build=True, allow_other_env=False,
                command=f"hcce study run {study.source} (seed {seed}, stage {stage.name})",
            )  # fmt: skip
        except OtherBuild as exc:
            raise ExperimentError(f"{exc}; go on with the code the study began with") from None
    run = store.RunDir.open(out)
    epochs = run.latest_checkpoint() or 0
    met_at = next((e for e in sorted(checks) if checks[e]["met"]), None)
    # the run ended before its budget with no check met: only a give-up stops it so
    gave_up = stage.give_up is not None and met_at is None and epochs < stage.epochs
    test = _judge(rp.load(str(out)), stage, study.test_lifetimes, test_seed(seed))
    metrics = run.metrics().epochs()
    result = {
        "format": FORMAT,
        "version": RESULT_VERSION,
        "seed": seed,
        "stage": stage.name,
        "experiment": exp.name,
        "stopped_by_check": met_at,
        "gave_up_at": epochs if gave_up else None,
        "best_score": _best_of(metrics["best_score"]),
        "epochs": epochs,
        "evaluations": int(np.nansum(metrics["evaluations"])),
        "checks": len(checks),
        "check_lifetimes": len(checks) * study.check_lifetimes,
        "met": bool(test["met"]),
        "test": test,
        "wall_seconds": (run.summary() or {}).get("wall_seconds"),
        "study_seconds": time.perf_counter() - start,
        "build": run.build,
        "command": f"hcce study run {study.source} --seed {seed} --stage {stage.name}",
    }
    atomic.write_json(result_path, result)
    return result


def _added_seeds(old: str, new: str) -> list[int] | None:
    """The seeds study text ``new`` adds where it is ``old`` with more seeds and nothing else
    changed (every old seed kept: a result on disk stays in the study's reports); else None."""
    if not store.same_config(old, new, ignore=("seeds",)):
        return None
    before, after = (tomllib.loads(text).get("seeds", []) for text in (old, new))
    if not set(before) <= set(after):
        return None
    return [s for s in after if s not in before]


def run_study(
    study: Study,
    study_dir: str | Path,
    *,
    seeds: Sequence[int] | None = None,
    stages: Sequence[str] | None = None,
    say: Callable[[str], None] = print,
    backend: str = "local",
    **ray,
) -> list[dict]:
    """Run (or go on with) every seed's chain of stages: locally one after the other on all
    cores, or with ``backend="ray"`` one Ray task per seed (``address``, ``cpus_per_seed``);
    a seed's chain stops at its first stage that fails. Returns the results of this call."""
    study_dir = Path(study_dir)
    study_dir.mkdir(parents=True, exist_ok=True)
    marker = study_dir / "study.toml"
    if marker.is_file():
        old = marker.read_text(encoding="utf-8")
        if not store.same_config(old, study.text):
            added = _added_seeds(old, study.text)
            if added is None:
                raise ExperimentError(
                    f"{study_dir}: holds another study (its study.toml differs); "
                    "choose another directory"
                )
            # more draws of the same pipeline: the directory's copy lists them from now on
            atomic.write_text(marker, study.text)
            if added:  # (else the same seeds in another order)
                say(f"{study_dir}: seeds added to the study: {', '.join(map(str, added))}")
    else:
        atomic.write_text(marker, study.text)
    if backend == "ray":
        return _run_on_ray(study, study_dir, list(seeds or study.seeds), stages, say, **ray)
    if backend != "local":
        raise ExperimentError(f"unknown study backend {backend!r}; choose local or ray")
    results = []
    for seed in seeds or study.seeds:
        results += run_chain(study, study_dir, seed, stages, say)
    return results


def run_chain(
    study: Study,
    study_dir: Path,
    seed: int,
    stages: Sequence[str] | None = None,
    say: Callable[[str], None] = print,
) -> list[dict]:
    """One seed's chain of stages (those named in ``stages``, default all), stopping at its
    first stage that fails (unless that stage's ``gate`` is off: a screen of a later stage
    that must run whatever its source's own result)."""
    results = []
    for stage in study.stages:
        if stages and stage.name not in stages:
            continue
        result = run_stage(study, Path(study_dir), seed, stage, say)
        results.append(result)
        say(_result_line(result))
        if not result["met"] and stage.gate:
            break
    return results


def _result_line(r: dict) -> str:
    return (f"seed {r['seed']} {r['stage']}: {'met' if r['met'] else 'NOT met'} "
            f"(epochs {r['epochs']}, evaluations {r['evaluations']:,})")  # fmt: skip


def _chain_task(text: str, source: str, study_dir: str, seed: int, stages) -> list[dict]:
    """What a Ray worker runs: one seed's chain, from the study's text (nothing of ours is
    pickled but strings and plain results)."""
    study = study_from_text(text, source)
    return run_chain(study, Path(study_dir), seed, stages, say=lambda _: None)


def _run_on_ray(
    study: Study,
    study_dir: Path,
    seeds: list[int],
    stages: Sequence[str] | None,
    say: Callable[[str], None],
    address: str | None = None,
    cpus_per_seed: int | None = None,
) -> list[dict]:
    """Every seed's chain as one Ray task (a seed per worker): the same numbers as running
    them here one after the other, given the same host devices and kernel threads per task
    (the workers' environment: :func:`hcce.parallel.worker.worker_env`). The study directory
    must be on a filesystem every node sees."""
    import os

    from hcce.parallel.ray_backend import compile_cache_dir, connect, import_ray
    from hcce.parallel.worker import worker_env

    ray = import_ray()
    started = connect(address)
    try:
        total = int(ray.cluster_resources().get("CPU", 1))
        cpus = cpus_per_seed or max(1, min(total, (os.cpu_count() or 1)) // max(1, len(seeds)))
        import jax

        # as many host devices as here (within its CPUs): the same compiled code, cached
        devices = max(1, min(cpus, jax.local_device_count()))
        env = worker_env(cpus, compile_cache_dir(), devices)
        task = ray.remote(_chain_task).options(num_cpus=cpus, runtime_env={"env_vars": env})
        refs = {task.remote(study.text, study.source, str(study_dir.resolve()), seed, stages): seed
                for seed in seeds}  # fmt: skip
        say(f"{len(refs)} seeds on Ray, {cpus} CPUs each")
        results: dict[int, list[dict]] = {}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            seed = refs[ready[0]]
            results[seed] = ray.get(ready[0])
            for r in results[seed]:
                say(_result_line(r))
    finally:
        if started:
            ray.shutdown()
    return [r for seed in seeds for r in results[seed]]


# ---- results -------------------------------------------------------------------------------
def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of k successes in n (95% by default); (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def collect(study: Study, study_dir: str | Path) -> dict:
    """Every stage result on disk and the success rates: per stage over the seeds whose run of
    it has ended, and for the whole chain over the seeds whose chain has ended (all stages
    met, or one failed: a chain stops at its first failure, or goes on past an ungated one
    and then counts as failed)."""
    study_dir = Path(study_dir)
    rows, chain_k, chain_n = [], 0, 0
    for seed in study.seeds:
        all_met = True
        for i, stage in enumerate(study.stages):
            result = read_json(study_dir / f"seed-{seed}" / f"{stage.name}.json")
            if result is None:
                break  # still to run
            rows.append(result)
            all_met &= bool(result["met"])
            if (not result["met"] and stage.gate) or i == len(study.stages) - 1:
                chain_n += 1
                chain_k += all_met
                break
    rates = {}
    for stage in study.stages:
        got = [r for r in rows if r["stage"] == stage.name]
        k = sum(bool(r["met"]) for r in got)
        rates[stage.name] = {"met": k, "runs": len(got), "wilson95": list(wilson(k, len(got)))}
    rates["chain"] = {"met": chain_k, "runs": chain_n, "wilson95": list(wilson(chain_k, chain_n))}
    return {"study": study.name, "seeds": list(study.seeds), "results": rows, "rates": rates}


def met_label(result: dict) -> str:
    """A stage result's outcome in words: yes, no, or no with the epoch its run gave up."""
    if result["met"]:
        return "yes"
    at = result.get("gave_up_at")
    return "no" if at is None else f"no (gave up at {at})"


def ecdf(values: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The empirical distribution of ``values``: sorted values and the fraction <= each."""
    x = np.sort(np.asarray(values, np.float64))
    return x, np.arange(1, len(x) + 1) / max(len(x), 1)
