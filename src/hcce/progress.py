"""Live progress of an evolution run for the terminal (Rich): epoch, evaluations/s, best
fitness per species, ETA. Used by the CLI; the runner only calls ``on_epoch(state, log)``."""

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
        self.task = self.progress.add_task(label, total=epochs, completed=start, rate="")
        self.last = time.perf_counter()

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
            best = "  ".join(
                f"{name} {stats['best']:.3g}"
                for name, stats in log["species"].items()
                if not name.startswith(("distance", "light", "reward")) and "->" not in name
            )
            self.progress.update(self.task, advance=1, rate=f"{rate:.1f} evals/s")
            self.progress.console.print(
                f"epoch {log['epoch']}: {log['n_evaluations']} evaluations, best {best}",
                highlight=False,
            )

        return on_epoch
