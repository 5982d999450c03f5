"""A real run to kill (used by test_store_resume.py): the coevo engine with a toy evaluator,
checkpointing every epoch through the store. Prints ``done <epochs>`` after each epoch.

    python store_kill_child.py RUN_DIR N_EPOCHS [--slow SECONDS] [--die-at-record EPOCH]

``--die-at-record E`` SIGKILLs the process itself just before checkpoint ``E``'s record is
written (its ``.npz`` already renamed into place): the worst moment for a crash.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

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
    engine = coevo.make_engine(species, coevo.EngineConfig(coverage="best", chunk_size=16))
    return engine, separable_evaluator(separable_targets(DIMS, 3), jitter=0.3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("epochs", type=int)
    ap.add_argument("--slow", type=float, default=0.0)
    ap.add_argument("--die-at-record", type=int, default=None)
    args = ap.parse_args()

    from hcce import store
    from hcce.store import atomic

    if args.die_at_record is not None:
        doomed = f"epoch_{args.die_at_record:06d}.json"
        real = atomic.write_json

        def write_json(path, obj):
            if path.name == doomed:
                os.kill(os.getpid(), signal.SIGKILL)
            real(path, obj)

        atomic.write_json = write_json

    engine, evaluate = engine_and_evaluator()

    def report(state, log):
        print(f"done {state.epoch}", flush=True)
        time.sleep(args.slow)

    with store.RunDir.create(args.run_dir, CONFIG, "kill-toy", seed=SEED, resume=True) as run:
        store.evolve(run, engine, evaluate, args.epochs, on_epoch=report)
        run.finish({})
    print("finished", flush=True)


if __name__ == "__main__":
    sys.exit(main())
