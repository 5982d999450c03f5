"""hcce vs DEAP cooperative coevolution (Potter & De Jong), same problem and evaluation budget,
side by side over several seeds. Needs the ``bench`` extra: ``pip install -e '.[bench]'``."""

from __future__ import annotations

import sys

from hcce.xla_setup import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(2)
    from hcce.coevo.bench import run

    run(quick="--quick" in sys.argv[1:])
