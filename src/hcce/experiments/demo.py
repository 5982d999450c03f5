"""``hcce demo``: the three stages at demo size, each seeding the next (docs/model.md §7), then a
replay figure of the redesigned champion. A stage whose run is already finished in the
output folder is reused, an unfinished one resumed: nothing finished is ever overwritten."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from hcce import store
from hcce.experiments.runner import OnEpoch, run_experiment

STAGES = ("demo-motor", "demo-wm-ss", "demo-redesign")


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
