"""Thin script around ``hcce.bench.network`` (same as ``hcce bench network``)."""

from hcce.xla_setup import configure_host_devices

configure_host_devices(2)

import sys  # noqa: E402

from hcce.bench.network import run  # noqa: E402

if __name__ == "__main__":
    run(quick="--quick" in sys.argv)
