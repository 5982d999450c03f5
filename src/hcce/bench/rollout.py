"""The closed-loop benchmark (``hcce bench``, docs/model.md §9): the stage-2 model driving the robot
through whole lifetimes with plasticity and the measure reductions on, as an evaluation runs.

Measured side by side in one process: rollout throughput at several batch sizes on the
fastest brain path, split over the host devices as evaluations run (``run_lifetimes``) and on
one device; where that path is the native kernel, the same batches with the step outside the
brain in native code too (``[evaluation] env = "native"``, its own last bits); the pure-JAX
baseline (the dense masked plastic ``vmap``, one device); the
NumPy reference step of the same network; the machine's fp32 matrix-multiply peak (NumPy) and
a streaming ceiling (the simplest fused Hebbian update over as many synapses, jitted); compile
time; peak memory; and a paper-scale epoch of ``redesign`` extrapolated from a measured
fraction of it.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import sys
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console
from rich.table import Table

from hcce.bench.timing import best_time


@dataclass(frozen=True)
class Row:
    path: str
    batch: int
    devices: int
    steps_per_s: float
    compile_s: float
    env: str = "xla"


def random_batch(batch: int, quick: bool):
    """The closed-loop bench's batch: ``batch`` random genomes of the ``redesign`` stage-2
    model (a short world when ``quick``), planned as one lifetime of OS rewards on a common
    key: ``(exp, params, keys, schedule, lesion, reducer, measure config)``."""
    from hcce.bench.network import random_genomes
    from hcce.experiments.evaluator import make_reducer, measure_config, plan_lifetimes
    from hcce.experiments.runner import resolve_experiment
    from hcce.world.config import WorldConfig
    from hcce.world.protocol import strategy_schedule

    exp = resolve_experiment("redesign")
    world = WorldConfig(trials=1, pair_steps=50) if quick else exp.world
    exp = dataclasses.replace(exp, world=world)
    keys = jax.random.key(0)[None]  # common random numbers: one lifetime key for the batch
    schedules = strategy_schedule("os", world)[None]
    params, keys, schedule, lesion = plan_lifetimes(
        exp, random_genomes(exp.model, batch), keys, schedules
    )
    return exp, params, keys, schedule, lesion, make_reducer(exp), measure_config(exp)


def time_rollout(
    path: str, batch: int, quick: bool, devices: int | None = None, env: str = "xla"
) -> Row:
    """One closed-loop configuration; ``devices`` None: all host devices (as evaluations);
    ``env``: the step outside the brain in XLA or in native code (native path only)."""
    from hcce.brain.rollout import RolloutConfig, run_lifetimes, split_devices

    exp, params, keys, schedule, lesion, reducer, mcfg = random_batch(batch, quick)
    config = RolloutConfig(world=exp.world, backend=path, record=mcfg.agents, env=env)
    n = split_devices(batch, 1, devices)
    run = lambda: run_lifetimes(params, keys, schedule, lesion, config, reducer, devices=n)  # noqa: E731
    start = time.perf_counter()
    jax.block_until_ready(run())
    first = time.perf_counter() - start
    seconds = best_time(run, repeats=1 if quick else 2)
    steps = batch * exp.world.lifetime_steps
    return Row(path, batch, n, steps / seconds, max(first - seconds, 0.0), env)


def matmul_peak(n: int) -> float:
    """fp32 GFLOP/s of NumPy's matrix multiply (the machine's BLAS)."""
    a = np.random.default_rng(0).random((n, n), dtype=np.float32)
    seconds = best_time(lambda: a @ a, repeats=3)
    return 2 * n**3 / seconds / 1e9


def streaming_ceiling(n_synapses: int, batch: int) -> float:
    """Synapse-updates/s of ``w <- clip(w + eta x y, 0, 1)``, one fused jitted pass, the batch
    split over the host devices as the rollout is (so both are measured on the same cores)."""
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    from hcce.brain.rollout import split_devices

    mesh = Mesh(jax.local_devices()[: split_devices(batch, 1)], ("d",))
    w = jax.device_put(jnp.full((batch, n_synapses), 0.5, jnp.float32), NamedSharding(mesh, P("d")))
    x = jnp.linspace(0, 1, n_synapses, dtype=jnp.float32)
    update = jax.jit(lambda w: jnp.clip(w + 0.01 * x * 0.5, 0.0, 1.0))
    seconds = best_time(lambda: update(w), repeats=5, warmup=True)
    return batch * n_synapses / seconds


def reference_rate(quick: bool) -> float:
    from hcce.bench.models import stage2_spec
    from hcce.bench.network import time_reference

    return time_reference(stage2_spec(), 0.2 if quick else 2.0)


# Where a step's time goes: each part's share is what the step loses when that part alone is
# left out (RolloutConfig.ablate); the rest (scan, read-out, carries, the parts' overlap) is
# what remains.
ABLATIONS = {"kernel": ("brain",), "world": ("world",), "measures": ("measures",)}


def step_shares(path: str, batch: int, quick: bool) -> dict[str, float]:
    """Shares of a closed-loop step (same batch, devices and kernel threads as the rollout
    rows) spent in the brain step (the kernel), the world, the measures and the rest."""
    from hcce.brain.rollout import RolloutConfig, run_lifetimes

    exp, params, keys, schedule, lesion, reducer, mcfg = random_batch(batch, quick)
    base = RolloutConfig(world=exp.world, backend=path, record=mcfg.agents)

    def seconds(config: RolloutConfig) -> float:
        run = lambda: run_lifetimes(params, keys, schedule, lesion, config, reducer)  # noqa: E731
        return best_time(run, repeats=1 if quick else 3, warmup=True)

    full = seconds(base)
    shares = {
        part: max(0.0, (full - seconds(dataclasses.replace(base, ablate=skip))) / full)
        for part, skip in ABLATIONS.items()
    }
    shares["rest"] = 1.0 - sum(shares.values())
    return {**shares, "step_us": full / (batch * exp.world.lifetime_steps) * 1e6}


# The shipped stage 2 and the evaluations one of its epochs makes once coverage fills. Real
# runs: studies/paper-chain's seed-1 redesign-pm-t12, epochs 8-29 of 2026-12-19 at 051626a,
# had 1,842-1,973 distinct assemblies (median 1,878); since assemblies of one decoded network
# are evaluated once (2026-12-23), three redesign-pm-t12 runs' epochs 4, 26 and 51 evaluate
# 1,892, 1,749 and 1,643 of their 1,964, 1,930 and 1,888 (neutral variants accumulate as a
# run goes on): about 1,750 over a run. The budget's bound is far above (3,300).
SHIPPED_STAGE_2 = "redesign-pm-t12"
SHIPPED_STAGE_2_EVALUATIONS = 1750


def shipped_stage2_projection(rate: float, epochs: int = 70) -> dict:
    """The shipped stage 2 (:data:`SHIPPED_STAGE_2`, its own T and lifetimes per task) at
    :data:`SHIPPED_STAGE_2_EVALUATIONS` evaluations an epoch and the measured rollout rate."""
    from hcce.experiments.runner import resolve_experiment
    from hcce.experiments.summary import epoch_budget

    budget = epoch_budget(resolve_experiment(SHIPPED_STAGE_2))
    per_eval = budget["lifetimes_per_evaluation"] * budget["steps_per_lifetime"]
    seconds = SHIPPED_STAGE_2_EVALUATIONS * per_eval / rate
    return {
        "shipped_stage2_experiment": SHIPPED_STAGE_2,
        "shipped_stage2_evaluations_per_epoch": SHIPPED_STAGE_2_EVALUATIONS,
        "shipped_stage2_assembly_steps_per_epoch": SHIPPED_STAGE_2_EVALUATIONS * per_eval,
        "shipped_stage2_epoch_seconds": seconds,
        "projected_run_minutes_shipped_stage2": seconds * epochs / 60,
    }


def shipped_stage2_env(brain: str) -> str:
    """The env step the shipped stage 2 resolves to under ``brain`` (its file names one)."""
    from hcce.experiments.evaluator import env_step_of
    from hcce.experiments.runner import resolve_experiment

    return env_step_of(resolve_experiment(SHIPPED_STAGE_2), brain)


def epoch_projection(rate: float, quick: bool) -> dict[str, float]:
    """A paper-scale ``redesign`` epoch, from its budget and the measured rollout rate: the
    paper's protocol (one lifetime per task), and the shipped config's (``lifetimes``)."""
    from hcce.experiments.runner import resolve_experiment
    from hcce.experiments.summary import epoch_budget

    shipped = resolve_experiment("redesign")
    paper = dataclasses.replace(
        shipped, evaluation=dataclasses.replace(shipped.evaluation, lifetimes=1)
    )
    out: dict[str, float] = {"epochs": 70}
    for suffix, exp in (("", paper), ("_shipped", shipped)):
        budget = epoch_budget(exp)
        per_eval = budget["lifetimes_per_evaluation"] * budget["steps_per_lifetime"]
        out[f"epoch_seconds{suffix}"] = budget["max_evaluations"] * per_eval / rate
        out[f"epoch_seconds_no_coverage{suffix}"] = budget["top_assemblies"] * per_eval / rate
    out["shipped_lifetimes"] = shipped.evaluation.lifetimes
    return out


def _rate(row: Row) -> float:
    return row.steps_per_s


def native_env_keys(native_env: Row | None, best: Row) -> dict:
    """The best native-env row beside the headline (XLA env) row, and the shipped stage 2
    projected at its rate; None where the native kernel is not the fastest path."""
    if native_env is None:
        keys = ("assembly_steps_per_s_native_env", "native_env_batch", "native_env_ratio",
                "projected_run_minutes_shipped_stage2_native_env")  # fmt: skip
        return dict.fromkeys(keys)
    projection = shipped_stage2_projection(native_env.steps_per_s)
    return {
        "assembly_steps_per_s_native_env": native_env.steps_per_s,
        "native_env_batch": native_env.batch,
        "native_env_ratio": native_env.steps_per_s / best.steps_per_s,
        "projected_run_minutes_shipped_stage2_native_env": projection[
            "projected_run_minutes_shipped_stage2"
        ],
    }


def measure(quick: bool) -> dict:
    from hcce.brain.backend import resolve_backend
    from hcce.neural.native.build import gather_mode

    fastest = resolve_backend("auto")
    batches = (8,) if quick else (32, 64, 128, 256)
    rows = [time_rollout(fastest, b, quick) for b in batches]
    if jax.local_device_count() > 1:  # the same path on one device, for the split's share
        rows.append(time_rollout(fastest, batches[-1] if quick else 64, quick, devices=1))
    if fastest == "native":  # the closed loop's env step in native code too, same batches
        rows += [time_rollout(fastest, b, quick, env="native") for b in batches]
    if fastest != "jax":  # the straightforward dense masked plastic vmap, same run
        rows.append(time_rollout("jax", batches[-1] if quick else 64, quick, devices=1))
    # the headline is the default experiment's step (env = "xla"), as at earlier commits
    best = max((r for r in rows if r.path == fastest and r.env == "xla"), key=_rate)
    native_env = max((r for r in rows if r.env == "native"), key=_rate, default=None)
    baseline = next(r for r in rows if r.path == "jax" and r.devices == 1)
    from hcce.bench.models import stage2_spec

    synapses = stage2_spec().n_synapses
    peak = matmul_peak(256 if quick else 1024)
    ceiling = streaming_ceiling(synapses, 8 if quick else 64)
    ref = reference_rate(quick)
    projection = epoch_projection(best.steps_per_s, quick)
    # each share compiles the model once more (~15 s): not in a quick smoke run
    shares = None if quick else step_shares(fastest, best.batch, quick)
    sups = best.steps_per_s * synapses
    return {
        "rows": [r.__dict__ for r in rows],
        "path": fastest,
        "best_batch": best.batch,
        "best_devices": best.devices,
        "assembly_steps_per_s": best.steps_per_s,
        "synapse_updates_per_s": sups,
        "baseline_ratio": best.steps_per_s / baseline.steps_per_s,
        "reference_ratio": best.steps_per_s / ref,
        "matmul_gflops": peak,
        # a synapse update is ~10 flops (rule polynomial, drive, clip): a rough share of peak
        "peak_fraction": sups * 10 / (peak * 1e9),
        "streaming_fraction": sups / ceiling,
        "epoch_seconds": projection["epoch_seconds"],
        "projected_run_minutes": projection["epoch_seconds"] * 70 / 60,
        "projected_run_minutes_no_coverage": projection["epoch_seconds_no_coverage"] * 70 / 60,
        # the shipped redesign evaluates `lifetimes` lifetimes per task (docs/reproduction.md)
        "shipped_lifetimes": projection["shipped_lifetimes"],
        "projected_run_minutes_shipped": projection["epoch_seconds_shipped"] * 70 / 60,
        # the shipped stage 2 itself, at a real run's evaluations per epoch (random genomes'
        # rate: an evolution's batch, which shares structure, runs faster: bench epoch)
        **shipped_stage2_projection(best.steps_per_s),
        # share of a step (at the best batch) in the kernel, the world, the measures, the rest
        "step_shares": shares,
        **native_env_keys(native_env, best),
        # the step the shipped stage 2 runs here: native where the kernel is the brain
        "shipped_stage2_env": shipped_stage2_env(fastest),
        # how the kernel's tile path read presynaptic values (speed only; random genomes take
        # the tile path alone)
        "kernel_gather": gather_mode() if fastest == "native" else None,
        "compile_seconds": best.compile_s,
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "quick": quick,
    }


def run(quick: bool = False, console: Console | None = None, as_json: bool = False) -> dict:
    out = measure(quick)
    if as_json:
        json.dump({k: v for k, v in out.items()}, sys.stdout)
        sys.stdout.write("\n")
        return out
    console = console or Console()
    table = Table(title="closed-loop rollout, stage-2 model (plasticity and measures on)")
    for col in ("brain", "env", "B", "devices", "assembly-steps/s", "compile s"):
        table.add_column(col, justify="right")
    for r in out["rows"]:
        table.add_row(
            r["path"],
            r["env"],
            str(r["batch"]),
            str(r["devices"]),
            f"{r['steps_per_s']:,.0f}",
            f"{r['compile_s']:.1f}",
        )
    console.print(table)
    for key in ("assembly_steps_per_s", "synapse_updates_per_s", "baseline_ratio",
                "reference_ratio", "matmul_gflops", "peak_fraction", "streaming_fraction",
                "epoch_seconds", "projected_run_minutes", "projected_run_minutes_no_coverage",
                "projected_run_minutes_shipped", "shipped_stage2_epoch_seconds",
                "projected_run_minutes_shipped_stage2", "compile_seconds",
                "peak_memory_mb"):  # fmt: skip
        console.print(f"  {key}: {out[key]:.4g}")
    if out["native_env_ratio"] is not None:
        console.print(
            f'  with env = "native" (B = {out["native_env_batch"]}): '
            f"{out['assembly_steps_per_s_native_env']:,.0f} assembly-steps/s, "
            f"{out['native_env_ratio']:.2f}x the XLA env step; shipped stage 2 projected to "
            f"{out['projected_run_minutes_shipped_stage2_native_env']:.0f} min"
            + (" (the step it runs)" if out["shipped_stage2_env"] == "native" else ""),
            highlight=False,
        )
    if out["kernel_gather"] is not None:
        console.print(f"  kernel tile path's presynaptic reads: {out['kernel_gather']}")
    sh = out["step_shares"]
    if sh is not None:
        console.print(
            f"  where a step goes (B = {out['best_batch']}, {sh['step_us']:.2f} us an "
            f"assembly-step): kernel {sh['kernel']:.0%}, world {sh['world']:.0%}, measures "
            f"{sh['measures']:.0%}, the rest {sh['rest']:.0%}",
            highlight=False,
        )
    console.print(
        f"  (shipped stage 2: {out['shipped_stage2_experiment']} at "
        f"{out['shipped_stage2_evaluations_per_epoch']:,} evaluations an epoch)"
    )
    console.print(
        "  (random genomes share no structure: the epoch projections use their rate; "
        "`hcce bench epoch --run RUN` times an actual epoch)"
    )
    if quick:
        console.print("  (quick: a short world and tiny batches; numbers are not the targets')")
    return out
