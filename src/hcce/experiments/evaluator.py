"""The evaluator handed to the coevo engine: genomes of K assemblies -> per-task measures.

``evaluate(batch, key)`` decodes the assemblies' genomes into one batched network, puts every
(task, lifetime) on the batch axis next to the assemblies, runs all lifetimes in one jitted
closed-loop call (``hcce.brain.rollout``) and reduces eq. (3)–(6) on the fly. The lifetime
keys under the epoch's evaluation key are the key tree's (:func:`hcce.coevo.keys.lifetime_keys`:
task, then lifetime; pair and step keys are the world's). The same key for every assembly
(common random numbers), and nothing from a genome's content, so results do not depend on
batch order or chunking.

``[evaluation] counterbalance``: a task's lifetimes come in pairs whose first cues are on
opposite sides (:func:`hcce.world.protocol.counterbalanced_keys`). With two lifetimes drawn
independently, half the epochs give both the same first cue; a network that picks one arm on
its first run and keeps the strategy that choice happened to follow is then scored right (or
wrong) on the whole task by luck, and selection cannot see whether it can switch strategy.
"""

from __future__ import annotations

import collections
import functools
import hashlib
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from hcce.brain.measures import MeasureConfig, finalize, init_accumulator, scalar_names, update
from hcce.brain.rollout import (
    Reducer,
    RolloutConfig,
    chunk_for_memory,
    compiled_bytes,
    device_memory_budget,
    run_lifetimes,
)
from hcce.coevo.assembly import distinct_genomes, distinct_rows
from hcce.coevo.keys import lifetime_keys
from hcce.experiments.spec import Experiment
from hcce.neural.params import build_params
from hcce.world.protocol import counterbalanced_keys


def measure_config(exp: Experiment) -> MeasureConfig:
    return MeasureConfig.for_world(
        exp.world,
        wm_agent=exp.measures["wm"],
        c_agent=exp.measures["choice"],
        r_agent=exp.measures["reward"],
    )


def make_reducer(exp: Experiment) -> Reducer:
    config = measure_config(exp)
    return _reducer(config, tuple((name, exp.model.agent(name).n_e) for name in config.agents))


@functools.lru_cache(maxsize=64)
def _reducer(config: MeasureConfig, n_neurons: tuple[tuple[str, int], ...]) -> Reducer:
    # One Reducer object per (config, sizes): it is a static argument of the jitted rollout,
    # so equal experiments (e.g. successive replays of one champion) reuse the compiled code.
    sizes = dict(n_neurons)
    return Reducer(
        init=lambda: init_accumulator(config, sizes),
        update=update,
        finalize=lambda acc: finalize(acc, config),
    )


def network_digests(model, genomes: Mapping[str, np.ndarray], rows: int = 256) -> list[bytes]:
    """Per assembly, its decoded network as the BLAKE2b-256 digests of its agents' parameters
    (every leaf of :func:`~hcce.neural.params.build_params` in float64 on the host, of which
    the rollout's only input from a genome, the same leaves cast to float32, is a function),
    agent after agent. An agent's parameters depend on its own genome and the genomes of the
    links onto it only, so each distinct such combination is decoded once (a frozen agent
    once an epoch), ``rows`` at a time to bound memory. Distinct genomes often decode to one
    network: a radius gene that moves without crossing a grid distance, a rule gene inside
    its bin, a link terminal off the plane wherever it lies. Two agents share a digest only
    by a BLAKE2b-256 collision (about 2^-256 for a pair)."""
    k = next(iter(genomes.values())).shape[0]
    per_agent = []
    for agent in model.agents:
        inputs = [agent.name, *(link.name for link in model.links_onto(agent.name))]
        keep, expand = distinct_genomes({n: genomes[n] for n in inputs})
        digests: list[bytes] = []
        for start in range(0, len(keep), rows):
            piece = keep[start : start + rows]
            part = {name: g[piece] for name, g in genomes.items()}
            params = build_params(model, part, np.float64, host=True, only=(agent.name,))
            digests += _row_digests(jax.tree.leaves(params), len(piece))
        per_agent.append([digests[e] for e in expand])
    return [b"".join(d[i] for d in per_agent) for i in range(k)]


def _row_digests(leaves: Sequence[np.ndarray], n: int) -> list[bytes]:
    assert all(leaf.shape[0] == n for leaf in leaves), "a parameter without a batch axis"
    flat = [np.ascontiguousarray(leaf).reshape(n, -1).view(np.uint8) for leaf in leaves]
    out = []
    for i in range(n):
        h = hashlib.blake2b(digest_size=32)
        for leaf in flat:
            h.update(leaf[i])
        out.append(h.digest())
    return out


def distinct_networks(model, genomes: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(keep, expand)`` of the assemblies by decoded network (:func:`network_digests`):
    what :func:`hcce.coevo.ask` merges for this evaluator. Exact: an evaluation depends on
    the decoded network and the epoch's key only (nothing else of a genome reaches the
    rollout), so assemblies of one network get the same measures bit for bit."""
    return distinct_rows(network_digests(model, genomes))


def env_step_of(exp: Experiment, brain: str) -> str:
    """The closed loop's step outside the brain under ``brain`` (a resolved backend): the
    experiment's ``[evaluation] env``, where the brain is native (the native env step reads
    the kernel's buffers); the XLA step otherwise."""
    return exp.evaluation.env if brain == "native" else "xla"


def plan_lifetimes(
    exp: Experiment,
    genomes: Mapping[str, np.ndarray],
    keys: jax.Array,
    schedules: np.ndarray,
    lesion: Sequence[str] = (),
):
    """The rollout's arguments (:func:`~hcce.brain.rollout.run_lifetimes`) for K assemblies
    that each live R lifetimes: the one planner of evaluation, replay, the criteria's controls
    and the benchmarks. Row ``r·K + i`` is assembly i in lifetime r, with key ``keys[r]``
    (shared by the K assemblies: common random numbers) and strategy schedule
    ``schedules[r]`` (``[R, n_pairs]``); the ``lesion`` agents are silenced in every row. The
    parameters are the K decoded networks, each genome decoded once: the rollout repeats them
    over the R lifetimes and prepares each brain once (:func:`~hcce.brain.rollout.lifetimes`)."""
    k = next(iter(genomes.values())).shape[0]
    reps = len(keys)
    schedules = np.asarray(schedules, np.int32)
    if schedules.shape != (reps, exp.world.n_pairs):
        raise ValueError(
            f"plan_lifetimes: schedules {schedules.shape} for {reps} lifetimes of "
            f"{exp.world.n_pairs} pairs"
        )
    names = [a.name for a in exp.model.agents]
    mask = np.zeros((reps * k, len(names)), np.float32)
    for agent in lesion:
        mask[:, names.index(agent)] = 1.0
    params = build_params(exp.model, genomes)
    return params, keys, jnp.asarray(np.repeat(schedules, k, 0)), jnp.asarray(mask)


def _lifetime_means(per_lifetime: dict) -> dict:
    """Scalar measures only (``[lifetimes, K]``), averaged over the lifetimes of each task."""
    return {
        t: {m: v.mean(0).astype(np.float64) for m, v in ms.items() if v.ndim == 2}
        for t, ms in per_lifetime.items()
    }


# Chunks a native closed-loop call takes at once (Evaluator.merges): 256 assemblies of the
# shipped stage 2, the size measured; the chunks left over after the last full call go one a
# call (call_spans).
NATIVE_MERGES = 4


def call_spans(n_chunks: int, merges: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of each evaluation call over ``n_chunks`` chunks: ``merges`` chunks a
    call, then those left over one a call. Each call shape is compiled when a run first meets
    it (~20-30 s on two busy cores): a leftover call of all that is left would meet up to
    ``merges`` shapes in a run, one a call meets two. The leftovers lose only the merging's
    small gain (docs/performance.md)."""
    full = n_chunks // merges * merges
    spans = [(at, at + merges) for at in range(0, full, merges)]
    return spans + [(at, at + 1) for at in range(full, n_chunks)]


@dataclass(frozen=True)
class Evaluator:
    """A callable ``evaluate(batch, key) -> {task: {measure: [K]}}`` for one experiment."""

    experiment: Experiment
    backend: str
    lesion: tuple[str, ...] = ()
    lifetimes: int = 1
    groups: bool = True  # the native kernel's group path (same numbers; off to measure it)
    gather: bool | None = None  # its tile path by the gather instruction (None: the host's)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_reducer", make_reducer(self.experiment))
        record = measure_config(self.experiment).agents
        config = RolloutConfig(
            world=self.experiment.world,
            backend=self.backend,
            record=record,
            groups=self.groups,
            gather=self.gather,
            env=env_step_of(self.experiment, self.backend),
        )
        object.__setattr__(self, "_config", config)

    def __call__(self, batch: Mapping[str, np.ndarray], key: jax.Array) -> dict:
        return _lifetime_means(self.run(batch, key))

    def map(self, chunks: Sequence[Mapping[str, np.ndarray]], key: jax.Array) -> list[dict]:
        """``[self(chunk, key) for chunk in chunks]``, runs of up to :meth:`merges`
        consecutive chunks evaluated in one call (the engine's ``evaluate.map``).

        On a CPU every call is dispatched before the first is read (JAX runs them in order,
        asynchronously): Python prepares call n + 1 (decoding, packing) while call n runs,
        and a device that finishes its share of a call first goes on with its share of the
        next, where each would otherwise wait with a core idle. An accelerator's call is
        sized to half its memory (:meth:`chunk_size`), so there each call is read before the
        next is dispatched. The same calls on the same inputs in the same order, so the
        same numbers."""
        merges, ahead = self.merges(), self.calls_in_flight()
        out, running = [], collections.deque()

        def read_oldest() -> None:
            sizes, dispatched = running.popleft()
            merged = _lifetime_means(self._collect(*dispatched))
            edges = np.cumsum([0, *sizes])
            out.extend(
                {t: {m: v[a:b] for m, v in ms.items()} for t, ms in merged.items()}
                for a, b in itertools.pairwise(edges)
            )

        for at, stop in call_spans(len(chunks), merges):
            group = chunks[at:stop]
            sizes = [len(next(iter(c.values()))) for c in group]
            batch = {n: np.concatenate([c[n] for c in group]) for n in group[0]}
            running.append((sizes, self._dispatch(batch, key)))
            if ahead is not None and len(running) >= ahead:
                read_oldest()
        while running:
            read_oldest()
        return out

    def calls_in_flight(self) -> int | None:
        """Evaluation calls :meth:`map` keeps dispatched at once: all of them (None) where a
        call is not sized to the device's memory, as on a CPU (one call ahead only measured
        no gain there: the devices' shares of a call differ in length, docs/performance.md);
        1 where :meth:`chunk_size` fills half of it (an accelerator's memory budget)."""
        return None if device_memory_budget() is None else 1

    def merges(self) -> int:
        """Chunks one evaluation call takes at once. Under the native env step a call is one
        closed loop in the kernel whose results do not depend on the call's shape (its sums
        have a fixed order, hcce.neural.ordered; its env step is the same code per row), and
        a bigger call gives its groups more assemblies to share structure among and its
        devices fewer joins: 4 chunks, the same numbers, 1.06-1.11x on real stage-2 epochs
        (docs/performance.md). Elsewhere one chunk a call: under the XLA step (scans of 16)
        merging measured no gain, and the JAX brain step's products may differ in the last
        bits between shapes."""
        return NATIVE_MERGES if self._config.env == "native" else 1

    def _arguments(self, batch: Mapping[str, np.ndarray], key: jax.Array):
        """The rollout's arguments: every (task, lifetime) of the K assemblies on the batch."""
        exp = self.experiment
        tasks = list(exp.tasks)
        keys = lifetime_keys(key, len(tasks), self.lifetimes)
        if exp.evaluation.counterbalance:
            keys = counterbalanced_keys(keys)
        keys = keys.reshape(-1)  # task, then lifetime
        schedules = np.repeat([exp.tasks[t] for t in tasks], self.lifetimes, 0)
        return plan_lifetimes(exp, batch, keys, schedules, self.lesion)

    def memory_bytes(self, k: int) -> int:
        """Device memory of one evaluation call on ``k`` assemblies (compiled, not run)."""
        lengths = self.experiment.model.genome_lengths()
        batch = {name: np.zeros((k, n)) for name, n in lengths.items()}
        args = self._arguments(batch, jax.random.key(0))
        return compiled_bytes(*args, self._config, self._reducer)

    def chunk_size(self) -> int:
        """Assemblies per evaluation call on the device this evaluator runs on
        (:func:`evaluation_chunk` with half its memory as the budget): the same on every
        device of one kind, so a run resumed on one keeps its chunk shape (the JAX brain
        step's products may differ in the last bits between shapes; the native closed loop's
        sums have a fixed order, hcce.neural.ordered)."""
        return evaluation_chunk(self, device_memory_budget())

    def run(self, batch: Mapping[str, np.ndarray], key: jax.Array) -> dict:
        """Per task and measure, ``[lifetimes, K]`` arrays (and per-trial ``[L, K, T]``)."""
        return self._collect(*self._dispatch(batch, key))

    def _dispatch(self, batch: Mapping[str, np.ndarray], key: jax.Array):
        """The rollout of ``batch`` started (JAX dispatches it without waiting) and its K."""
        k = next(iter(batch.values())).shape[0]
        reduced, _ = run_lifetimes(*self._arguments(batch, key), self._config, self._reducer)
        return reduced, k

    def _collect(self, reduced: dict, k: int) -> dict:
        """:meth:`run`'s result from a dispatched rollout (waits for it)."""
        tasks = list(self.experiment.tasks)
        out = {}
        for i, task in enumerate(tasks):
            rows = slice(i * self.lifetimes * k, (i + 1) * self.lifetimes * k)
            out[task] = {
                m: np.asarray(v)[rows].reshape(self.lifetimes, k, *v.shape[1:])
                for m, v in reduced.items()
                if np.ndim(v) >= 1
            }
        return out


def evaluation_chunk(evaluator: Evaluator, budget: int | None) -> int:
    """Assemblies per evaluation call. On a CPU (``budget`` None) the experiment's
    ``chunk_size``, sized for the cache; on an accelerator the largest multiple of it whose
    compiled rollout fits ``budget`` bytes, up to an epoch's bound on evaluations: one call
    then fills the device."""
    from hcce.experiments.summary import epoch_budget

    exp = evaluator.experiment
    chunk = exp.evaluation.chunk_size
    if budget is None:
        return chunk
    cap = epoch_budget(exp)["max_evaluations"]
    return chunk_for_memory(chunk, evaluator.memory_bytes, budget, cap)


def backend_evaluator(experiment: Experiment | str, brain: str, lifetimes: int) -> Evaluator:
    """The evaluator an evaluation backend builds (:func:`hcce.parallel.make_backend`'s
    ``factory``, passed by reference): from the experiment here, or from its text on a Ray
    worker; ``brain`` (auto, jax, native) is resolved where it runs."""
    from hcce.brain.backend import resolve_backend
    from hcce.experiments.spec import experiment_from_text

    if isinstance(experiment, str):
        experiment = experiment_from_text(experiment, "<experiment shipped to a worker>")
    return Evaluator(experiment, resolve_backend(brain), lifetimes=lifetimes)


def measure_names(exp: Experiment) -> dict[str, Sequence[str]]:
    """Per task, the scalar measures an expression may name (for validating expressions)."""
    names = scalar_names(measure_config(exp))
    return {t: names for t in exp.tasks}
