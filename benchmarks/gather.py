"""The kernel's tile path reading a vector slot's presynaptic values by the gather instruction
against scalar loads, side by side in one process on this machine (``HCCE_GATHER``; the
default is :func:`hcce.neural.native.build.hardware_gather`'s choice for this CPU's vendor).

    python benchmarks/gather.py                   # random genomes (the tile path only), B = 128
    python benchmarks/gather.py --run RUN_DIR     # a run's next epoch, 4 chunks, as a run calls

Both variants are compiled first and checked to give the same results bit for bit; then they
alternate, A B then B A, so that drifting machine load falls on both, and each pair gives one
ratio (loads over instruction: above 1, the instruction is faster). Only AVX-512 builds have
the instruction: on an AVX2 build both variants are scalar loads and the ratio is noise.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="a run directory: time its next epoch")
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--batch", type=int, default=128, help="random genomes per call")
    parser.add_argument("--env", choices=("xla", "native"), default="native")
    args = parser.parse_args()

    from hcce.xla_setup import configure_cli_compilation_cache, configure_host_devices

    configure_host_devices(min(2, os.cpu_count() or 1))
    configure_cli_compilation_cache()
    import jax
    import numpy as np

    from hcce.neural.native import load
    from hcce.neural.native.build import default_build, gather_mode

    load()
    runs = {how: make_run(args, how == "instruction") for how in ("instruction", "loads")}
    outs = {how: jax.device_get(run()) for how, run in runs.items()}  # compiles both
    jax.tree.map(np.testing.assert_array_equal, outs["instruction"], outs["loads"])
    print(f"build {default_build().isa}; this host's default: {gather_mode()}; same results")
    seconds = {how: [] for how in runs}
    for pair in range(args.pairs):
        order = list(runs) if pair % 2 == 0 else list(runs)[::-1]
        for how in order:
            start = time.perf_counter()
            jax.block_until_ready(runs[how]())
            seconds[how].append(time.perf_counter() - start)
        print(f"pair {pair}: instruction {seconds['instruction'][-1]:.3f} s, "
              f"loads {seconds['loads'][-1]:.3f} s, load {os.getloadavg()[0]:.1f}")  # fmt: skip
    ratios = [i / s for i, s in zip(seconds["instruction"], seconds["loads"], strict=True)]
    print("instruction / loads (time), each pair:", " ".join(f"{r:.3f}" for r in ratios))
    print(f"median {statistics.median(ratios):.3f}: loads are that many times as fast")


def make_run(args, instruction: bool):
    """A callable that evaluates the benchmark's batch once with the tile path's reads set."""
    if args.run is not None:
        from hcce.bench.epoch import next_epoch
        from hcce.coevo.engine import evaluate_batch
        from hcce.experiments.evaluator import NATIVE_MERGES, Evaluator

        exp, batch, key, _ = next_epoch(args.run, False)
        size = exp.evaluation.chunk_size or len(next(iter(batch.values())))
        evaluate = Evaluator(exp, "native", lifetimes=exp.evaluation.lifetimes, gather=instruction)
        part = {k: v[: size * NATIVE_MERGES] for k, v in batch.items()}
        return lambda: evaluate_batch(evaluate, part, key, size)
    from hcce.bench.rollout import random_batch
    from hcce.brain.rollout import RolloutConfig, run_lifetimes, split_devices

    exp, params, keys, schedule, lesion, reducer, mcfg = random_batch(args.batch, False)
    config = RolloutConfig(
        world=exp.world, backend="native", record=mcfg.agents, env=args.env, gather=instruction
    )
    devices = split_devices(args.batch, 1, None)
    return lambda: run_lifetimes(params, keys, schedule, lesion, config, reducer, devices=devices)


if __name__ == "__main__":
    main()
