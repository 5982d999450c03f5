"""The ``hcce`` command line: thin, calls importable functions of the modules (DESIGN §1).

XLA flags are set before JAX is imported (DESIGN §10), so nothing here imports JAX at module
level; each command imports what it needs.
"""

from __future__ import annotations

import importlib

import typer
from rich.console import Console

from hcce import __version__
from hcce.xla_setup import configure_host_devices

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Hierarchical Cooperative CoEvolution of brain-inspired cognitive systems.",
)
console = Console()

# Benchmarks live inside the package (DESIGN §2); name -> module with run(quick, devices, console).
BENCHMARKS = {
    "network": "hcce.bench.network",
    "world": "hcce.bench.world",
    "coevo": "hcce.coevo.bench",
}


@app.command()
def version() -> None:
    """Print the hcce version."""
    console.print(f"hcce {__version__}")


@app.command()
def bench(
    name: str = typer.Argument(..., help=f"which benchmark: {', '.join(BENCHMARKS)}"),
    quick: bool = typer.Option(False, help="tiny sizes, a smoke run"),
    host_devices: int = typer.Option(2, min=1, help="XLA:CPU host devices to expose"),
) -> None:
    """Run a benchmark and print throughput ratios measured side by side."""
    if name not in BENCHMARKS:
        known = ", ".join(BENCHMARKS)
        console.print(f"[red]error:[/] unknown benchmark {name!r}; choose one of: {known}")
        raise typer.Exit(2)
    configure_host_devices(host_devices)
    module = importlib.import_module(BENCHMARKS[name])
    module.run(quick=quick, console=console)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
