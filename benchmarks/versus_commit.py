"""This checkout against another commit, side by side on this machine: ``hcce bench --json``
(or another benchmark that prints JSON) run alternately by both, the median ratio printed.

    python benchmarks/versus_commit.py 3689242              # closed loop, 3 pairs
    python benchmarks/versus_commit.py 3689242 --key assembly_steps_per_s_native_env \
        --base-key assembly_steps_per_s                     # this side's native env step
    python benchmarks/versus_commit.py HEAD~3 --pairs 5 --key epoch_seconds --lower-is-better \
        -- epoch --run runs/redesign-pm-t12 --chunks 4    # a real run's next epoch
    python benchmarks/versus_commit.py 3689242 --run redesign-pm-t12 --epochs 3 \
        -- --source wm-ss=wm-ss                           # real runs, each side its own code

``--run EXPERIMENT`` times what a user runs instead of a benchmark: each side evolves the
experiment from scratch (``hcce run EXPERIMENT --epochs K`` in a temporary directory, the
arguments after ``--`` added), and its rate is the run's evaluations times the assembly-steps
of one evaluation over the wall time of its epochs after the first (the first compiles; a
later epoch can meet a new shape of an epoch's last call and compile it, which the persistent
compile cache serves from a side's second run on, so run two pairs or more). Both
sides run what their own code makes of the experiment (its defaults, its env step, its
evaluation count: distinct assemblies), and both evolutions differ where the codes do, so
their epochs are not the same batches; the rate is of each code's own run.

REV is checked out as a git worktree under ``.bench/REV`` (kept for the next call) and run with
this checkout's interpreter and dependencies, its own ``src`` first on ``PYTHONPATH``: the two
sides differ only in hcce's code. Runs alternate A, B, A, B ... so that drifting machine load
falls on both; each pair gives one ratio, and the median of the pairs is the answer. The load
average is printed beside every run: measure on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def worktree(rev: str) -> Path:
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    path = ROOT / ".bench" / sha[:12]
    if not (path / "src" / "hcce").is_dir():
        path.parent.mkdir(exist_ok=True)
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--force", "--detach", str(path), sha],
            check=True, capture_output=True,
        )  # fmt: skip
    return path


def bench(tree: Path, args: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    cmd = [sys.executable, "-m", "hcce.cli", "bench", *args, "--json"]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(cmd[2:])} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def steps_per_evaluation(config: Path) -> int:
    """Assembly-steps one evaluation of the run's experiment stands for (this checkout reads
    both sides' config.toml: the same experiment text gives the same count)."""
    if str(ROOT / "src") not in sys.path:
        sys.path.insert(0, str(ROOT / "src"))
    from hcce.experiments.runner import resolve_experiment

    exp = resolve_experiment(config)
    return len(exp.tasks) * exp.evaluation.lifetimes * exp.world.lifetime_steps


def real_run(tree: Path, experiment: str, epochs: int, args: list[str]) -> dict:
    """``hcce run EXPERIMENT --epochs K`` from scratch with TREE's code; the rate of its epochs
    after the first (the first compiles), from the run's own metrics."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    with tempfile.TemporaryDirectory(prefix="versus-") as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "hcce.cli", "run", experiment, "--epochs", str(epochs)]
        cmd += ["--out", str(out), *args]
        done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(f"{tree}: {' '.join(cmd[2:])} failed:\n{done.stderr[-2000:]}")
        with sqlite3.connect(out / "metrics.sqlite") as db:
            rows = db.execute("select epoch, evaluations, wall_time from epochs order by epoch")
            rows = [r for r in rows.fetchall() if r[0] >= 1]
        steps = steps_per_evaluation(out / "config.toml")
    evaluations, seconds = sum(r[1] for r in rows), sum(r[2] for r in rows)
    return {
        "assembly_steps_per_s": evaluations * steps / seconds,
        "ms_per_evaluation": 1e3 * seconds / evaluations,
        "epochs_timed": len(rows),
        "evaluations": evaluations,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Arguments after -- go to hcce bench (e.g. -- epoch --run RUN --chunks 4), or "
        "with --run to hcce run (e.g. -- --source wm-ss=wm-ss --seed 1).",
    )
    parser.add_argument("rev", help="the commit to compare against (B)")
    parser.add_argument("--pairs", type=int, default=3, help="A/B pairs to run")
    parser.add_argument("--key", default="assembly_steps_per_s", help="JSON key to compare")
    parser.add_argument(
        "--base-key", help="JSON key read from REV's output (default: --key), for a key REV lacks"
    )
    parser.add_argument("--lower-is-better", action="store_true", help="e.g. for seconds")
    parser.add_argument(
        "--run", metavar="EXPERIMENT", help="time real runs of EXPERIMENT instead of hcce bench"
    )
    parser.add_argument("--epochs", type=int, default=3, help="--run: epochs a run (>= 2)")
    # Everything after "--" goes to hcce bench as it is (argparse would read its options).
    argv = sys.argv[1:]
    cut = argv.index("--") if "--" in argv else len(argv)
    opts = parser.parse_args(argv[:cut])
    opts.bench_args = argv[cut + 1 :]
    if opts.run and opts.epochs < 2:
        parser.error("--run needs --epochs 2 or more: the first epoch compiles and is not timed")
    sides = {"this checkout": ROOT, opts.rev: worktree(opts.rev)}
    ratios, same_key = [], []
    for pair in range(opts.pairs):
        values, outs = {}, {}
        for name, tree in sides.items():
            load = os.getloadavg()[0]
            start = time.perf_counter()
            key = opts.key if tree == ROOT else (opts.base_key or opts.key)
            if opts.run:
                outs[name] = real_run(tree, opts.run, opts.epochs, opts.bench_args)
            else:
                outs[name] = bench(tree, opts.bench_args)
            values[name] = float(outs[name][key])
            took = time.perf_counter() - start
            print(f"pair {pair + 1} {name:>14}: {key} {values[name]:,.1f} "
                  f"({took:.0f} s, load {load:.2f})", flush=True)  # fmt: skip
        a, b = values["this checkout"], values[opts.rev]
        ratios.append(b / a if opts.lower_is_better else a / b)
        print(f"pair {pair + 1} ratio this/{opts.rev}: {ratios[-1]:.3f}", flush=True)
        if opts.base_key and opts.base_key != opts.key:  # the same key on both sides too
            a = float(outs["this checkout"][opts.base_key])
            same_key.append(b / a if opts.lower_is_better else a / b)
            print(f"pair {pair + 1} ratio this/{opts.rev} in {opts.base_key} on both sides: "
                  f"{same_key[-1]:.3f}", flush=True)  # fmt: skip
    median, low, high = statistics.median(ratios), min(ratios), max(ratios)
    print(f"median ratio this checkout / {opts.rev} over {len(ratios)} pairs: {median:.3f}")
    print(f"(min {low:.3f}, max {high:.3f})")
    if same_key:
        print(f"median ratio in {opts.base_key} on both sides: {statistics.median(same_key):.3f}")


if __name__ == "__main__":
    main()
