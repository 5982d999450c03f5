"""A real run to kill (used by test_store_resume.py and test_store_faults.py): the coevo
engine with a toy evaluator whose fitness rises, checkpointing every epoch through the store,
then its champion and summary. Prints ``done <epochs>`` after each epoch.

    python store_kill_child.py RUN_DIR N_EPOCHS [--slow SECONDS]

Started with ``HCCE_FAULT=POINT[@EPOCH]`` it kills itself at that point (:mod:`hcce.faults`).
"""

from __future__ import annotations

import argparse
import sys
import time

from hcce.experiments.loop import evolve

CONFIG = 'experiment = "kill-toy"\nepochs = 10\n'
SEED = 123
DIMS = {"A": 3, "B": 2, "C": 4}


def engine_and_evaluator():
    from hcce import coevo
    from hcce.coevo.toys import separable_evaluator, separable_targets

    species = [
        coevo.cg("top", 12, ["G1", "C"], fitness={"task": "score"}),
        coevo.cg("G1", 10, ["A", "B"], secondary={"task": ["part_A + part_B"]}),
        coevo.ps("A", 9, DIMS["A"]),
        coevo.ps("B", 8, DIMS["B"]),
        coevo.ps("C", 7, DIMS["C"], fitness={"task": "part_C"}),
    ]
    config = coevo.EngineConfig(
        coverage="best", chunk_size=16, champion_candidates=3, champion_lifetimes=2
    )
    engine = coevo.make_engine(species, config)
    return engine, separable_evaluator(separable_targets(DIMS, 3), jitter=0.3)


def run_toy(run_dir, epochs: int, on_epoch=None, config: str = CONFIG) -> None:
    """Run (or resume) the toy run in ``run_dir`` to its end: epochs, champion, summary."""
    from hcce import coevo, store

    engine, evaluate = engine_and_evaluator()
    with store.RunDir.create(run_dir, config, "kill-toy", seed=SEED, resume=True) as run:
        state, _ = evolve(engine, evaluate, epochs, run=run, on_epoch=on_epoch)
        champion = coevo.select_champion(engine, state, evaluate)
        store.save_coevo_champion(run, champion, {"toy": True})
        run.finish({"best_score": state.best_score})


def assert_identical(a, b, epochs: int) -> None:
    """Runs ``a`` and ``b`` end alike, bit for bit: every checkpoint's bytes, the final
    ecosystem, the metrics rows (but times) and the champion."""
    import numpy as np

    from hcce import store

    engine, _ = engine_and_evaluator()
    with store.RunDir.open(a) as ra, store.RunDir.open(b) as rb:
        assert ra.status == rb.status == "finished"
        assert ra.checkpoints.epochs() == rb.checkpoints.epochs() == list(range(1, epochs + 1))
        for e in ra.checkpoints.epochs():
            assert (
                ra.checkpoints.npz_path(e).read_bytes() == rb.checkpoints.npz_path(e).read_bytes()
            )
        sa, sb = store.load_state(ra, engine), store.load_state(rb, engine)
        assert sa.epoch == sb.epoch == epochs
        for table in ("populations", "fitness", "secondary"):
            for name in engine.names:
                x, y = getattr(sa, table)[name], getattr(sb, table)[name]
                assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (table, name)
        np.testing.assert_array_equal(sa.best_assembly, sb.best_assembly)
        assert sa.best_score == sb.best_score
        ma, mb = ra.metrics(), rb.metrics()
        assert ma.rows("species") == mb.rows("species")
        assert ma.rows("measures") == mb.rows("measures")
        cols = slice(0, 5)  # epoch, evaluations, assemblies, coverage, best_score (not times)
        assert [r[cols] for r in ma.rows("epochs")] == [r[cols] for r in mb.rows("epochs")]
        assert len(ma.rows("epochs")) == epochs
        assert ra.champion_path.read_bytes() == rb.champion_path.read_bytes()
        ca, cb = store.load_champion(a), store.load_champion(b)
        assert ca.ids == cb.ids and ca.reevaluation == cb.reevaluation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("epochs", type=int)
    ap.add_argument("--slow", type=float, default=0.0)
    args = ap.parse_args()

    def report(state, log):
        print(f"done {state.epoch}", flush=True)
        time.sleep(args.slow)

    run_toy(args.run_dir, args.epochs, report)
    print("finished", flush=True)


if __name__ == "__main__":
    sys.exit(main())
