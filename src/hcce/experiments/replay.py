"""Replaying a champion on fresh lifetimes: per-trial correctness, measures, the raw per-step
record, for the CLI's ``hcce replay`` and for figures (docs/model.md §5, §7; the paper's Figs. 5–6).

Replay keys come from their own stream, never used by an epoch or by champion selection:
the replay branch of the key tree (:func:`hcce.coevo.keys.replay_lifetime_keys`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from hcce import store
from hcce.brain.backend import resolve_backend
from hcce.brain.build_class import build_class
from hcce.brain.measures import CATALOG
from hcce.brain.rollout import RolloutConfig, run_lifetimes
from hcce.coevo.keys import replay_lifetime_keys
from hcce.experiments.evaluator import env_step_of, make_reducer, measure_config, plan_lifetimes
from hcce.experiments.spec import Experiment, ExperimentError, experiment_from_text
from hcce.world.protocol import strategy_schedule

SCALARS = tuple(m.name for m in CATALOG)


@dataclass(frozen=True)
class Champion:
    """A loaded champion, the one type every command reads a champion as: the experiment it
    was evolved in, one genome per PS species (agents and links; float64, flat), the ID genomes
    of its CG species, where it came from and its file's record (empty for one just chosen)."""

    experiment: Experiment
    genomes: dict[str, np.ndarray]  # PS species only, one genome each
    source: str
    record: dict
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # CG species' ID genomes

    @property
    def every_genome(self) -> dict[str, np.ndarray]:
        """Every species' genome, PS and CG (a redesign's source reads them all)."""
        return {**self.genomes, **self.groups}


def champion_of(
    exp: Experiment, genomes: Mapping[str, np.ndarray], source: str, record: dict | None = None
) -> Champion:
    """The champion of ``exp`` whose species have these genomes (a file's or the engine's)."""
    lengths = exp.model.genome_lengths()
    missing = [name for name in lengths if name not in genomes]
    if missing:
        raise ExperimentError(f"{source}: champion has no genome for {missing[0]!r}")
    agents = {name: np.asarray(genomes[name], np.float64).reshape(-1) for name in lengths}
    groups = {name: np.asarray(g) for name, g in genomes.items() if name not in lengths}
    return Champion(exp, agents, source, dict(record or {}), groups)


def load(name_or_path: str | Path, role: str = "replay") -> Champion:
    """A champion file, a run directory, or the name of a shipped champion, with the
    experiment it records; ``role`` says in the error what the experiment was needed for."""
    file = store.load_champion(name_or_path)
    text = file.meta.get("experiment_text")
    if not text:
        raise ExperimentError(f"{file.source}: champion records no experiment to {role}")
    exp = experiment_from_text(text, f"{file.source} (its experiment)")
    return champion_of(exp, file.genomes, file.source, file.record)


def with_sets(champion: Champion, sets: Sequence[str]) -> Champion:
    """The champion under its experiment with ``KEY=VALUE`` overrides (``--set``): e.g.
    ``world.trials=6``; the model must still fit its genomes."""
    if not sets:
        return champion
    exp = experiment_from_text(champion.experiment.text, champion.source, sets=tuple(sets))
    if exp.model.genome_lengths() != champion.experiment.model.genome_lengths():
        raise ExperimentError(
            f"{champion.source}: the overrides change the model its genomes encode"
        )
    return dataclasses.replace(champion, experiment=exp)


def with_trials(champion: Champion, trials: int) -> Champion:
    """The champion judged on lifetimes of ``trials`` trials (its experiment's own T by
    default). A lifetime is causal, so its first trials are those of a longer one: a champion
    evolved with T = 12 can be checked on the paper's T = 6."""
    exp = champion.experiment
    world = dataclasses.replace(exp.world, trials=trials)
    return dataclasses.replace(champion, experiment=dataclasses.replace(exp, world=world))


@dataclass(frozen=True)
class Replay:
    task: str
    trial_correct: np.ndarray  # [K, T] bool
    measures: dict[str, np.ndarray]  # scalar measures, [K]
    pairs: dict[str, np.ndarray]  # per-pair outcome, [K, 2T]
    trace: dict[str, np.ndarray] | None  # per-step fields [steps, K, ...] and activations
    build: dict  # the build class it ran on (docs/builds.md)


def champion_build(champion: Champion) -> dict | None:
    """The build class the champion's run evaluated on (None: it records none)."""
    return (champion.record.get("meta") or {}).get("build")


def check_replay(champion: Champion, task: str | Sequence[str], lesion: Sequence[str] = ()):
    """The strategy schedule of ``task`` for the champion's world, after checking the task
    and the lesioned agents (so a command can refuse them before it says it is working)."""
    schedule = strategy_schedule(task, champion.experiment.world)
    names = [a.name for a in champion.experiment.model.agents]
    for agent in lesion:
        if agent not in names:
            raise ExperimentError(f"lesion {agent!r}: no such agent (agents: {names})")
    return schedule


def replay(
    champion: Champion,
    task: str | Sequence[str] = "ss",
    lifetimes: int = 10,
    seed: int = 0,
    lesion: Sequence[str] = (),
    backend: str = "auto",
    trace: bool = True,
) -> Replay:
    """``lifetimes`` fresh lifetimes of the champion under ``task`` (``ss``, ``os``, ``any``,
    or one strategy per pair, e.g. a reversal), all in one batch."""
    exp = champion.experiment
    schedule = check_replay(champion, task, lesion)
    names = [a.name for a in exp.model.agents]
    genomes = {n: np.asarray(g).reshape(1, -1) for n, g in champion.genomes.items()}
    keys = replay_lifetime_keys(seed, lifetimes)
    schedules = np.broadcast_to(schedule, (lifetimes, exp.world.n_pairs))
    record = tuple(dict.fromkeys((*measure_config(exp).agents, *names)))
    brain = resolve_backend(backend)
    config = RolloutConfig(
        world=exp.world, backend=brain, record=record, env=env_step_of(exp, brain)
    )
    reduced, rec = run_lifetimes(
        *plan_lifetimes(exp, genomes, keys, schedules, lesion), config, make_reducer(exp), trace
    )
    reduced = jax.device_get(reduced)
    label = task if isinstance(task, str) else ">".join(task)
    flat = None
    if trace:
        fields, acts = jax.device_get(rec)
        flat = {**fields, **{f"act/{a}": v for a, v in acts.items()}}
        flat["trial"] = np.asarray(fields["pair"]) // 2
    return Replay(
        task=label,
        trial_correct=np.asarray(reduced["trial_correct"]),
        measures={m: np.asarray(reduced[m], np.float64) for m in SCALARS if m in reduced},
        pairs={m: np.asarray(v) for m, v in reduced.items() if m.startswith("pair_")},
        trace=flat,
        build=build_class(config.backend),
    )
