"""Hierarchical cooperative coevolution, generic (docs/model.md §6): a genome is an array, an
evaluation is a function the engine is handed. Nothing here knows brains or robots.

Declare the hierarchy as data, build an engine, run epochs::

    from hcce import coevo

    species = [
        coevo.cg("top", 40, ["G1", "C"], fitness={"task": "score"}),
        coevo.cg("G1", 30, ["A", "B"]),          # inherits the top's expressions
        coevo.ps("A", 20, genome_length=3),
        coevo.ps("B", 20, genome_length=3),
        coevo.ps("C", 20, genome_length=2, fitness={"task": "score * c_part"}),
    ]
    engine = coevo.make_engine(species, coevo.EngineConfig(coverage="best", chunk_size=64))
    state = coevo.init(engine, seed=0)
    for _ in range(30):                      # or ask -> evaluate -> tell, the loop yours:
        state, log = coevo.epoch(engine, state, evaluate)
        # asked = coevo.ask(engine, state); measures = my_backend(asked.batch, asked.key)
        # state, log = coevo.tell(engine, state, asked, measures)
    champion = coevo.select_champion(engine, state, evaluate)
    arrays, meta = coevo.to_data(engine.hierarchy, state)   # .npz + JSON, data only

**The evaluation interface.** ``evaluate(batch, key) -> measures``:

* ``batch``: ``dict[str, np.ndarray]``, one entry per PS species name, float64 genomes
  ``[K, d]`` in ``[0, 1]``; row ``k`` of every entry together is assembly ``k``. The ``K``
  assemblies of an epoch are distinct (de-duplicated by the PS IDs), in a canonical order.
* ``key``: a JAX PRNG key, the epoch's evaluation key, the same for every assembly of the
  epoch (common random numbers, docs/model.md §2). The evaluator derives task -> lifetime -> pair
  -> step keys below it (``jax.random.fold_in``), never from an assembly's content.
* ``measures``: ``{task: {measure: array [K]}}`` of floats; the fitness expressions of the
  species read them by name (``"E_tr * sqrt(E_wm)"`` for task ``"t1"``).

With ``EngineConfig(chunk_size=C)`` the engine calls ``evaluate`` on chunks of exactly ``C``
assemblies (the last padded by repeating its last assembly, the padding's results dropped),
all with the same key, so the populations do not depend on the batch size as long as the
evaluator computes each row from (genomes, key) alone. Champion re-evaluation calls it once
per fresh lifetime, with a key no epoch used (:mod:`.keys`).
"""

from .champion import Champion, select_champion
from .engine import (
    Asked,
    Distinct,
    Engine,
    Evaluate,
    ask,
    epoch,
    evaluate_batch,
    init,
    make_engine,
    tell,
)
from .errors import (
    CheckpointError,
    CoevoError,
    EvaluationError,
    FitnessExpressionError,
    HierarchyError,
    SeedError,
)
from .expr import FUNCTIONS, Expression, compile_expression, register_fitness
from .fitness import max_prod
from .hierarchy import Hierarchy, build_hierarchy
from .spec import EngineConfig, Operators, SpeciesSpec, cg, ps
from .state import EcoState, from_data, to_data

__all__ = [
    "FUNCTIONS",
    "Asked",
    "Champion",
    "CheckpointError",
    "CoevoError",
    "Distinct",
    "EcoState",
    "Engine",
    "EngineConfig",
    "Evaluate",
    "EvaluationError",
    "Expression",
    "FitnessExpressionError",
    "Hierarchy",
    "HierarchyError",
    "Operators",
    "SeedError",
    "SpeciesSpec",
    "ask",
    "build_hierarchy",
    "cg",
    "compile_expression",
    "epoch",
    "evaluate_batch",
    "from_data",
    "init",
    "make_engine",
    "max_prod",
    "ps",
    "register_fitness",
    "select_champion",
    "tell",
    "to_data",
]
