"""Thin script: seconds per demo-size epoch on local vs. ray (1 and 2 workers), Ray's overhead.

Usage: ``python benchmarks/bench_parallel.py [--quick]`` (the same as ``hcce bench parallel``).
"""

from __future__ import annotations

import sys

from hcce.xla_setup import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(2)
    from hcce.bench.parallel import run

    run(quick="--quick" in sys.argv[1:])
