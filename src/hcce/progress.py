"""Live progress of an evolution run for the terminal (Rich): epoch, evaluations/s, best
fitness per species (and the best assembly's path progress while every fitness is still 0,
the secondary score selection then runs on), ETA. Used by the CLI; the runner only calls
``on_epoch(state, log)``."""

from __future__ import annotations

import time
from collections.abc import Callable

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn


class EpochProgress:
    """A context manager whose :meth:`callback` is the runner's ``on_epoch``."""

    def __init__(self, console: Console, label: str, epochs: int, start: int = 0) -> None:
        self.console = console
        self.progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        # the first epoch of a process compiles (tens of seconds): say so instead of a frozen bar
        self.task = self.progress.add_task(
            label, total=epochs, completed=start, rate="compiling (first epoch)…"
        )
        self.last = time.perf_counter()
        self.first = True

    def __enter__(self) -> EpochProgress:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def callback(self) -> Callable[[object, dict], None]:
        def on_epoch(state: object, log: dict) -> None:
            now = time.perf_counter()
            rate = log["n_evaluations"] / max(now - self.last, 1e-9)
            self.last = now
            shown = {
                name: stats["best"]
                for name, stats in log["species"].items()
                if not name.startswith(("distance", "light", "reward")) and "->" not in name
            }
            best = "  ".join(f"{name} {value:.3g}" for name, value in shown.items())
            if shown and not any(shown.values()):
                best += f"  (all 0: ranked by path progress, best {_progress(log):.2f})"
            label = "evals/s incl. compile" if self.first else "evals/s"
            self.first = False
            self.progress.update(self.task, advance=1, rate=f"{rate:.1f} {label}")
            self.progress.console.print(
                f"epoch {log['epoch']}: {log['n_evaluations']} evaluations"
                f"{_merged(log)}, best {best}",
                highlight=False,
            )

        return on_epoch


def _progress(log: dict) -> float:
    """The best assembly's path progress (docs/model.md §5), averaged over its tasks."""
    values = [m["progress"] for m in log.get("best_measures", {}).values() if "progress" in m]
    return sum(values) / len(values) if values else float("nan")


def _merged(log: dict) -> str:
    """`` (N run: one per distinct network)`` where assemblies were merged, else nothing."""
    run = log["n_evaluated"]
    return "" if run == log["n_evaluations"] else f" ({run} run: one per distinct network)"
