"""Thin script: world robot-steps/s at B = 1 and B = 1024 vs. a per-robot loop.

Usage: ``python benchmarks/bench_world.py [--quick]`` (the same as ``hcce bench world``).
"""

from __future__ import annotations

import sys

from hcce.xla_setup import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(2)
    from hcce.bench.world import run

    run(quick="--quick" in sys.argv[1:])
