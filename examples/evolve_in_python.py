"""Define an experiment in Python and evolve it, watching every epoch.

    python examples/evolve_in_python.py [--epochs 3] [--out runs/example]

The experiment is a plain dict (the tables of an experiment file, docs/experiments.md):
stage 0's model, smaller populations and two trials per lifetime, so it runs in a minute. It
extends the shipped ``motor``, is written as TOML and run like any file; the callback sees
each epoch's state and log as it ends.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hcce.experiments import compose
from hcce.experiments.runner import run_experiment
from hcce.store import RunDir


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--out", default="runs/example")
    ap.add_argument("--size", type=int, default=20, help="population size of every species")
    args = ap.parse_args(argv)

    experiment = {
        "extends": "motor",
        "name": "example",
        "epochs": args.epochs,
        "seed": 2,
        "world": {"trials": 2},
        "ps": {"size": args.size},
        "species": {n: {"size": args.size} for n in ("CG1", "CG3", "top")},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    path = out.parent / f"{out.name}.toml"
    path.write_text(compose.dumps(experiment))

    def on_epoch(state, log) -> None:
        print(f"epoch {log['epoch']}: {log['n_evaluations']} assemblies evaluated, "
              f"best score {log['best_score']:.3f}")  # fmt: skip

    champion = run_experiment(path, out, on_epoch=on_epoch)
    with RunDir.open(out) as run:
        best = run.metrics().epochs()["best_score"]
    print(f"champion: {champion}; best score per epoch {[round(float(b), 3) for b in best]}")
    return {"champion": champion, "best": best}


if __name__ == "__main__":
    main()
