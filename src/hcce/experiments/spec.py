"""Experiment files (TOML): model, world, tasks, species hierarchy, fitness, operators, epochs,
and, for a redesign, which species are frozen or seeded from which earlier run (docs/model.md §7)::

    format_version = 1
    name = "motor"
    epochs = 40
    seed = 0

    [model]                    # a model table (hcce.brain.model), inline
    [world]                    # WorldConfig overrides: pair_steps, trials, hold_steps, ...
    [evaluation]               # coverage, chunk_size, backend, champion_candidates, ...
    [tasks]                    # task name -> strategy ("ss" | "os" | "any") or per-pair list
    any = "any"
    [measures]                 # agents of eq. (4)-(6): wm, choice, reward (each optional)
    [ps]                       # defaults for the PS species (one per agent and per link)
    size = 30
    [species.CG1]              # CG species; PS entries only to override size/operators/seeds
    members = ["PPC", "distance->PPC", "light->PPC"]
    size = 30
    fitness = { any = "E_tr" } # task -> expression (coevo's safe language)
    secondary = "auto"         # docs/model.md §5: floored fitness, then progress, then lean
    seed = { run = "motor" }   # initial population from that run (subtree included)
    frozen = "one"             # with from = "wm-ss": that run's champion, never varied

Errors name the file, the line and what is wrong.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hcce.brain.model import ModelFileError, model_from_dict, parse_toml, where
from hcce.coevo.spec import Operators
from hcce.errors import HcceError
from hcce.neural.spec import NetworkSpec
from hcce.world.config import MazeConfig, RobotConfig, SensorConfig, WorldConfig
from hcce.world.protocol import strategy_id

FORMAT_VERSION = 1
TOP_KEYS = {
    "format_version", "name", "description", "epochs", "seed", "model", "world",
    "evaluation", "tasks", "measures", "ps", "species",
}  # fmt: skip
SPECIES_KEYS = {"members", "size", "fitness", "secondary", "operators", "seed", "frozen", "from"}
WORLD_PARTS = {"maze": MazeConfig, "robot": RobotConfig, "sensors": SensorConfig}
WORLD_KEYS = {"pair_steps", "cue_steps", "reward_steps", "trials", "hold_steps", *WORLD_PARTS}
EVAL_KEYS = {
    "coverage", "chunk_size", "backend", "champion_candidates", "champion_lifetimes",
    "lifetimes", "counterbalance", "env",
}  # fmt: skip


COMPOSE_KEYS = {"extends", "replace"}  # a layer's, gone from the resolved experiment
MEASURE_KEYS = ("wm", "choice", "reward")


class ExperimentError(HcceError):
    """An experiment that cannot be run; the one-line message names file, line and problem."""


@dataclass(frozen=True)
class SpeciesDecl:
    """One species as the file declares it (sources not yet resolved)."""

    name: str
    kind: str  # "ps" | "cg"
    size: int | None
    members: tuple[str, ...] = ()
    genome_length: int | None = None
    fitness: dict | None = None
    secondary: Any = None  # "auto" | None | task -> expr or list
    operators: Operators = field(default_factory=Operators)
    seed_run: str | None = None  # initial population from this run (evolves)
    frozen: str | None = None  # "one" | "population", with from_run
    from_run: str | None = None


@dataclass(frozen=True)
class Evaluation:
    coverage: str = "best"
    chunk_size: int = 64
    backend: str = "auto"
    champion_candidates: int = 10
    champion_lifetimes: int = 20
    lifetimes: int = 1  # lifetimes per task per evaluation (mean of their measures)
    counterbalance: bool = False  # lifetimes in pairs with opposite first cues
    # The closed loop's step outside the brain: "xla" (compiled with the scan) or "native"
    # (one call into the kernel library, where the brain is native; its own last bits).
    env: str = "xla"


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    epochs: int
    seed: int
    model: NetworkSpec
    world: WorldConfig
    tasks: dict[str, tuple[int, ...]]  # task -> strategy id per pair
    measures: dict[str, str | None]  # "wm" / "choice" / "reward" -> agent name
    species: tuple[SpeciesDecl, ...]
    evaluation: Evaluation
    source: str = "<experiment>"
    text: str = ""  # the resolved experiment: what a run stores
    bases: tuple[str, ...] = ()  # what it extends, the first base first
    sets: tuple[str, ...] = ()  # the --set overrides applied


def _fail(source: str, text: str, needle: str, message: str) -> ExperimentError:
    return ExperimentError(f"{where(source, text, needle)}: {message}")


def _names(keys) -> str:
    return ", ".join(sorted(keys))


def check_keys(data: dict, source: str, text, layer: bool = False) -> None:
    """Every key of an experiment's tables is one it knows; an unknown one is named where it
    was written (``text``: the file's text, or the layers of a composed one). ``layer``: the
    data is one layer of a composed file, which may also say ``extends`` and ``replace``."""
    top = TOP_KEYS | COMPOSE_KEYS if layer else TOP_KEYS
    for key in data:
        if key not in top:
            raise _fail(source, text, key, f"unknown experiment key {key!r} "
                        f"(allowed: {_names(TOP_KEYS)})")  # fmt: skip
    for table, allowed, what in (
        ("world", WORLD_KEYS, "world setting"),
        ("evaluation", EVAL_KEYS, "evaluation setting"),
    ):
        for key in data.get(table, {}) if isinstance(data.get(table), dict) else ():
            if key not in allowed:
                raise _fail(source, text, key, f"unknown {what} {key!r} "
                            f"(allowed: {_names(allowed)})")  # fmt: skip
    world = data.get("world") if isinstance(data.get("world"), dict) else {}
    for part, config in WORLD_PARTS.items():
        sub = world.get(part, {})
        if not isinstance(sub, dict):
            raise _fail(source, text, part, f"[world.{part}] must be a table")
        fields = {f.name for f in dataclasses.fields(config)}
        for key in sub:
            if key not in fields:
                raise _fail(source, text, key, f"unknown [world.{part}] setting {key!r} "
                            f"(allowed: {_names(fields)})")  # fmt: skip
    measures = data.get("measures", {})
    for key in measures if isinstance(measures, dict) else ():
        if key not in MEASURE_KEYS:
            raise _fail(source, text, key, f"unknown measure agent {key!r} (wm, choice, reward)")
    ps = data.get("ps", {})
    if not isinstance(ps, dict) or set(ps) - {"size", "operators"}:
        raise _fail(source, text, "[ps]", "[ps] takes size and operators")
    species = data.get("species", {})
    for name, entry in species.items() if isinstance(species, dict) else ():
        unknown = sorted(set(entry) - SPECIES_KEYS) if isinstance(entry, dict) else []
        if unknown:
            at = where(source, text, f"species.{name}" if "->" not in name else name)
            raise ExperimentError(f"{at}: species {name!r}: unknown key {unknown[0]!r} "
                                  f"(allowed: {_names(SPECIES_KEYS)})")  # fmt: skip


def _operators(table: Any, at: str) -> Operators:
    if table is None:
        return Operators()
    if not isinstance(table, dict):
        raise ExperimentError(f"{at}: operators must be a table")
    names = {f.name for f in dataclasses.fields(Operators)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ExperimentError(f"{at}: unknown operator {unknown[0]!r}")
    try:
        return Operators(**table)
    except (TypeError, ValueError) as exc:
        raise ExperimentError(f"{at}: {exc}") from None


def _tasks(table: Any, world: WorldConfig, source: str, text: str) -> dict[str, tuple[int, ...]]:
    if not isinstance(table, dict) or not table:
        raise ExperimentError(f"{source}: [tasks] must name at least one task")
    tasks = {}
    for name, value in table.items():
        try:
            if isinstance(value, str):
                tasks[name] = (strategy_id(value),) * world.n_pairs
            elif isinstance(value, list) and len(value) == world.n_pairs:
                tasks[name] = tuple(strategy_id(v) for v in value)
            else:
                raise ValueError(f"a strategy name or a list of {world.n_pairs} (one per pair)")
        except ValueError as exc:
            raise _fail(source, text, f"{name} =", f"task {name!r}: {exc}") from None
    return tasks


def _world(table: Any, source: str, text: str) -> WorldConfig:
    if not isinstance(table, dict):
        raise ExperimentError(f"{source}: [world] must be a table")
    try:
        parts = {part: WORLD_PARTS[part](**table[part]) for part in WORLD_PARTS if part in table}
        return WorldConfig(**{**table, **parts})
    except (TypeError, ValueError) as exc:
        # the dataclass names ("MazeConfig.stem_length") as the file spells them
        message = str(exc).replace("WorldConfig.", "[world] ")
        for part, config in WORLD_PARTS.items():
            message = message.replace(f"{config.__name__}.", f"[world.{part}] ")
        named = re.search(r"\] (\w+)", message)  # locate the setting itself where it was set
        raise _fail(source, text, named.group(1) if named else "[world]", message) from None


BRAIN_STEPS = ("auto", "jax", "native")
ENV_STEPS = ("xla", "native")


def _evaluation(table: dict, source: str, text: str) -> Evaluation:
    """``[evaluation]``, each value checked (coverage and the champion's numbers again by the
    engine): one line naming the key."""
    for key in ("chunk_size", "champion_candidates", "champion_lifetimes", "lifetimes"):
        value = table.get(key, 1)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise _fail(
                source, text, key, f"[evaluation] {key} must be an integer >= 1, got {value!r}"
            )
    choices = (("backend", BRAIN_STEPS), ("coverage", ("best", "random", "none")))
    for key, allowed in (*choices, ("env", ENV_STEPS)):
        value = table.get(key, allowed[0])
        if value not in allowed:
            raise _fail(
                source, text, key,
                f"[evaluation] {key} must be one of {', '.join(allowed)}, got {value!r}",
            )  # fmt: skip
    counterbalance = table.get("counterbalance", False)
    if not isinstance(counterbalance, bool):
        raise _fail(
            source, text, "counterbalance",
            f"[evaluation] counterbalance must be true or false, got {counterbalance!r}",
        )  # fmt: skip
    lifetimes = table.get("lifetimes", 1)
    if counterbalance and lifetimes % 2:
        raise _fail(
            source, text, "counterbalance",
            "[evaluation] counterbalance pairs a task's lifetimes: lifetimes must be even, "
            f"got {lifetimes}",
        )  # fmt: skip
    return Evaluation(**table)


def _species(data: dict, model: NetworkSpec, source: str, text: str) -> tuple[SpeciesDecl, ...]:
    ps_defaults = data.get("ps", {})
    size = ps_defaults.get("size")
    if size is not None and (not isinstance(size, int) or isinstance(size, bool) or size < 1):
        raise _fail(source, text, "[ps]", f"[ps] size must be an integer >= 1, got {size!r}")
    table = data.get("species")
    if not isinstance(table, dict) or not table:
        raise ExperimentError(f"{source}: an experiment needs [species.NAME] tables")
    lengths = model.genome_lengths()
    decls = []
    for name, entry in table.items():
        at = where(source, text, f"species.{name}" if "->" not in name else name)
        if not isinstance(entry, dict):
            raise ExperimentError(f"{at}: species {name!r} must be a table")
        is_cg = "members" in entry
        if not is_cg and name not in lengths:
            raise ExperimentError(
                f"{at}: species {name!r} has no members and is no agent or link of the model"
            )
        if is_cg and name in lengths:
            raise ExperimentError(f"{at}: {name!r} is an agent or link; it cannot have members")
        seed = entry.get("seed")
        if seed is not None and (not isinstance(seed, dict) or set(seed) != {"run"}):
            raise ExperimentError(f'{at}: species {name!r}: seed must be {{ run = "NAME" }}')
        frozen = entry.get("frozen")
        if frozen is not None and "from" not in entry:
            raise ExperimentError(f'{at}: frozen species {name!r} needs from = "RUN"')
        ops = entry.get("operators", ps_defaults.get("operators") if not is_cg else None)
        decls.append(
            SpeciesDecl(
                name=name,
                kind="cg" if is_cg else "ps",
                size=entry.get("size", None if is_cg else ps_defaults.get("size")),
                members=tuple(entry.get("members", ())),
                genome_length=None if is_cg else lengths[name],
                fitness=entry.get("fitness"),
                secondary=entry.get("secondary", "auto" if "fitness" in entry else None),
                operators=_operators(ops, at),
                seed_run=seed["run"] if seed else None,
                frozen=frozen,
                from_run=entry.get("from"),
            )
        )
    declared = {d.name for d in decls}
    members = {m for d in decls for m in d.members}
    for name in lengths:  # every agent and link not declared is a PS species with defaults
        if name in members and name not in declared:
            if "size" not in ps_defaults:
                raise _fail(source, text, "[ps]", f"PS species {name!r} needs a size ([ps] size)")
            decls.append(
                SpeciesDecl(
                    name=name,
                    kind="ps",
                    size=ps_defaults["size"],
                    genome_length=lengths[name],
                    operators=_operators(ps_defaults.get("operators"), source),
                )
            )
    _check_hierarchy(decls, lengths, source, text)
    return tuple(decls)


def _check_hierarchy(decls: list[SpeciesDecl], lengths: dict, source: str, text: str) -> None:
    """What the engine would trip over later, named here: sizes, members that exist, every
    agent and link of the model evolved by some species."""
    names = {d.name for d in decls}
    for d in decls:
        at = where(source, text, f"species.{d.name}" if "->" not in d.name else d.name)
        size_ok = isinstance(d.size, int) and not isinstance(d.size, bool) and d.size >= 1
        if d.frozen is None and d.size is not None and not size_ok:
            raise ExperimentError(
                f"{at}: species {d.name!r}: size must be an integer >= 1, got {d.size!r}"
            )
        if d.kind == "cg" and d.frozen is None and d.size is None:
            raise ExperimentError(f"{at}: CG species {d.name!r} needs a size")
        for member in d.members:
            if member not in names:
                raise ExperimentError(
                    f"{at}: species {d.name!r}: member {member!r} is no species, agent or "
                    "link of the model"
                )
    members = {m for d in decls for m in d.members}
    for name in lengths:
        if name not in members:
            what = "link" if "->" in name else "agent"
            raise ExperimentError(
                f"{source}: {what} {name!r} is in no species (add it to a CG's members)"
            )


def experiment_from_text(
    text: str, source: str = "<experiment>", origin=None, sets: tuple[str, ...] = ()
) -> Experiment:
    """Parse and validate an experiment's text (``source`` names it in errors). A text that
    extends a base, or given ``--set`` overrides ``sets``, is resolved first
    (:mod:`hcce.experiments.compose`); ``origin``: the layers errors are located in."""
    try:
        data = parse_toml(text, source)
    except ModelFileError as exc:
        raise ExperimentError(str(exc)) from None
    if "extends" in data or "replace" in data or sets:
        from hcce.experiments.compose import from_text

        return experiment_from_resolved(from_text(text, source, sets), source)
    text, shown = (text, text) if origin is None else (origin, text)
    check_keys(data, source, text)
    if data.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
        raise ExperimentError(f"{source}: format_version must be {FORMAT_VERSION}")
    try:
        model = model_from_dict(data.get("model", {}), source, text)
    except ModelFileError as exc:
        raise ExperimentError(str(exc)) from None
    world = _world(data.get("world", {}), source, text)
    evaluation = data.get("evaluation", {})
    measures = data.get("measures", {})
    agents = {a.name for a in model.agents}
    for key, agent in measures.items():
        if agent not in agents:
            raise _fail(
                source, text, f'"{agent}"', f"measure {key!r} names unknown agent {agent!r}"
            )
    epochs, seed = data.get("epochs", 10), data.get("seed", 0)
    for label, value in (("epochs", epochs), ("seed", seed)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise _fail(source, text, label, f"{label} must be an integer >= 0, got {value!r}")
    return Experiment(
        name=data.get("name", Path(source).stem),
        description=data.get("description", ""),
        epochs=epochs,
        seed=seed,
        model=model,
        world=world,
        tasks=_tasks(data.get("tasks"), world, source, text),
        measures={k: measures.get(k) for k in MEASURE_KEYS},
        species=_species(data, model, source, text),
        evaluation=_evaluation(evaluation, source, text),
        source=source,
        text=shown,
    )


def experiment_from_resolved(resolved, source: str) -> Experiment:
    """The experiment of a :class:`hcce.experiments.compose.Resolved`: its resolved text, errors
    located in its layers, its bases and overrides recorded."""
    exp = experiment_from_text(resolved.text, source, resolved.origin)
    return dataclasses.replace(exp, bases=tuple(resolved.chain[:-1]), sets=resolved.sets)


def load_experiment(path: str | Path, sets: tuple[str, ...] = ()) -> Experiment:
    """An experiment file, its bases (``extends``) and ``sets`` applied."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot read the experiment ({exc.strerror})") from None
    return experiment_from_text(text, str(path), sets=tuple(sets))
