"""``hcce demo``: stage 0 at full scale (it learns: best fitness 0 -> 1.0 in a few epochs),
stages 1 and 2 at demo size, each seeded from the one before (docs/model.md §7), then the
shipped stage-2 champion on fresh lifetimes (its per-trial success, the paper's Figs. 5-6). A
stage whose run is already finished in the output folder is reused, an unfinished one resumed:
nothing finished is ever overwritten."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from hcce import store
from hcce.experiments import replay as rp
from hcce.experiments.runner import OnEpoch, run_experiment

STAGES = ("demo-motor", "demo-wm-ss", "demo-redesign")
SHIPPED = "redesign-pm-t12"  # the shipped stage-2 champion, replayed at the paper's T = 6
SHIPPED_TRIALS = 6
LIFETIMES = 10
# what the demo-size stages can and cannot show, said once at the end
DEMO_SIZE = (
    "demo-wm-ss and demo-redesign ran at demo size (populations of 12-20, 2 trials, 4 epochs): "
    "they show each stage seeded and frozen from the one before, and are far too small to "
    "learn the task; a full stage 1 takes 10-20 min and a full stage 2 1-2 h on 2 cores, "
    "and docs/studies.md says how often they succeed from scratch"
)


def run_stage(name: str, out: Path, on_epoch: OnEpoch | None, say: Callable[[str], None]) -> Path:
    run_dir = out / name
    if (run_dir / "run.json").is_file():
        run = store.RunDir.open(run_dir)
        if run.status == "finished":
            say(f"{name}: finished run found in {run_dir}, reused")
            return run.champion_path
        say(f"{name}: unfinished run found in {run_dir}, resumed")
        return run_experiment(name, run_dir, resume=True, on_epoch=on_epoch, command="hcce demo")
    say(f"{name}: running into {run_dir}")
    return run_experiment(name, run_dir, on_epoch=on_epoch, command="hcce demo")


def demo(
    out: Path,
    on_epoch: Callable[[str], OnEpoch] | None = None,
    say: Callable[[str], None] = print,
) -> dict[str, Path]:
    """Run (or reuse) every stage into ``out``; returns each stage's champion file."""
    out.mkdir(parents=True, exist_ok=True)
    return {
        name: run_stage(name, out, on_epoch(name) if on_epoch else None, say) for name in STAGES
    }


def fitness_rise(run_dir: Path) -> tuple[float, float, int]:
    """(best fitness of the first epoch, of the best epoch, epochs), read back from the run's
    metrics.sqlite, where anyone can check them."""
    with store.RunDir.open(run_dir) as run:
        best = run.metrics().epochs()["best_score"]
    return float(best[0]), float(np.nanmax(best)), len(best)


def shipped_champion() -> rp.Champion:
    """The shipped stage-2 champion, judged on lifetimes of the paper's T = 6."""
    return rp.with_trials(rp.load(SHIPPED), SHIPPED_TRIALS)


def shipped_replays(
    champion: rp.Champion, lifetimes: int | None = None, seed: int = 0
) -> dict[str, rp.Replay]:
    """``champion`` (:func:`shipped_champion`) under OS and under SS rewards, ``lifetimes``
    (default :data:`LIFETIMES`) fresh lifetimes each."""
    lifetimes = lifetimes or LIFETIMES
    return {task: rp.replay(champion, task, lifetimes, seed) for task in ("os", "ss")}
