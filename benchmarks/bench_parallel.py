"""Thin script: seconds per demo-size epoch on local vs. ray (1 and 2 workers), Ray's overhead.

Usage: ``python benchmarks/bench_parallel.py [--quick] [EXPERIMENT]`` (the same as
``hcce bench parallel``; EXPERIMENT, e.g. ``motor`` for a paper-scale epoch, default
``demo-motor``).
"""

from __future__ import annotations

import sys

from hcce.xla_setup import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(2)
    from hcce.bench.parallel import run

    names = [a for a in sys.argv[1:] if not a.startswith("--")]
    run(quick="--quick" in sys.argv[1:], experiment=names[0] if names else None)
