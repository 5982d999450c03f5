"""Benchmark of the batched network step (``hcce bench network``), docs/model.md §9.

Times a lifetime chunk of the stage-2 network (docs/model.md §7 grids) as one jitted ``lax.scan``
for B = 1, 64, 256 assemblies, with weights fixed and with plasticity: the pure-JAX path on one
XLA host device and split over two, the native C++ kernel (``hcce.neural.native``) on one and
two threads, and the plain NumPy reference (``hcce.neural.reference``), all in one run.
Prints assembly-steps/s, dense synapse-updates/s, and the ratios side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec
from rich.console import Console
from rich.table import Table

from hcce.bench.models import stage2_spec, tiny_spec
from hcce.bench.timing import best_time, rate_for
from hcce.neural import reference
from hcce.neural.native import available, native_init, native_params, native_simulate
from hcce.neural.network import init_state, simulate
from hcce.neural.params import build_params
from hcce.neural.spec import NetworkSpec


@dataclass(frozen=True)
class Result:
    batch: int
    learn: bool
    devices: int  # XLA host devices (JAX path) or kernel threads (native path)
    steps_per_s: float  # assembly-steps per second
    path: str = "jax"


def random_genomes(spec: NetworkSpec, batch: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: rng.random((batch, n)) for name, n in spec.genome_lengths().items()}


def place(tree, devices: int, batch_axis: int = 0):
    """Put a pytree on one device, or split its batch axis over the first two."""
    if devices == 1:
        return jax.device_put(tree, jax.devices()[0])
    mesh = jax.make_mesh((devices,), ("b",), devices=jax.devices()[:devices])
    spec = PartitionSpec(*([None] * batch_axis), "b")
    return jax.device_put(tree, NamedSharding(mesh, spec))


def time_network(spec: NetworkSpec, batch: int, steps: int, learn: bool, devices: int) -> Result:
    params = place(build_params(spec, random_genomes(spec, batch)), devices)
    state = place(init_state(params), devices)
    rng = np.random.default_rng(1)
    sensors = jnp.asarray(rng.random((steps, batch, spec.n_sensor_inputs)), jnp.float32)
    sensors = place(sensors, devices, batch_axis=1)
    fn = jax.jit(simulate, static_argnames="learn")
    run = lambda: fn(params, state, sensors, learn=learn)  # noqa: E731
    jax.block_until_ready(run())  # compile
    return Result(batch, learn, devices, batch * steps / best_time(run))


def time_native(spec: NetworkSpec, batch: int, steps: int, learn: bool, threads: int) -> Result:
    params = build_params(spec, random_genomes(spec, batch))
    nparams = native_params(params)
    nstate = native_init(nparams, params)
    rng = np.random.default_rng(1)
    sensors = jnp.asarray(rng.random((steps, batch, spec.n_sensor_inputs)), jnp.float32)
    fn = jax.jit(native_simulate, static_argnames=("learn", "threads"))
    run = lambda: fn(nparams, nstate, sensors, learn=learn, threads=threads)  # noqa: E731
    jax.block_until_ready(run())  # compile
    return Result(batch, learn, threads, batch * steps / best_time(run), "native")


def time_reference(spec: NetworkSpec, min_seconds: float) -> float:
    """Assembly-steps/s of the NumPy reference, one assembly stepped in Python loops."""
    genomes = {k: v[0] for k, v in random_genomes(spec, 1).items()}
    net = reference.build(spec, genomes)
    holder = {"state": reference.init(net)}
    sensors = np.random.default_rng(1).random(spec.n_sensor_inputs)

    def one_step():
        holder["state"] = reference.step(net, holder["state"], sensors)

    return rate_for(one_step, min_seconds)


def measure(quick: bool) -> tuple[NetworkSpec, list[Result], float, str]:
    spec = tiny_spec() if quick else stage2_spec()
    batches = (1, 4) if quick else (1, 64, 256)
    steps = 5 if quick else 200
    n_dev = min(2, len(jax.devices()))
    results = []
    for batch in batches:
        for learn in (False, True):
            for devices in range(1, n_dev + 1):
                if batch % devices == 0 and (devices == 1 or batch > 1):
                    results.append(time_network(spec, batch, steps, learn, devices))
    native_ok, why = available()
    if native_ok:
        for batch in batches + ((64, 512) if not quick else ()):
            for learn in (False, True):
                for threads in (1, 2):
                    results.append(time_native(spec, batch, steps, learn, threads))
    return spec, results, time_reference(spec, 0.05 if quick else 2.0), why


def run(quick: bool = False, console: Console | None = None) -> list[Result]:
    console = console or Console()
    spec, results, ref_rate, native_status = measure(quick)
    synapses = spec.n_synapses
    table = Table(title=f"network step, {len(spec.agents)} agents, {synapses} dense synapses")
    columns = ("path", "B", "plasticity", "devices/threads", "assembly-steps/s")
    for col in (*columns, "synapse-updates/s", "x ref"):
        table.add_column(col, justify="right")
    table.add_row(
        "NumPy ref", "1", "on", "1", f"{ref_rate:,.0f}", f"{ref_rate * synapses:.3g}", "1"
    )
    for r in results:
        table.add_row(
            r.path,
            str(r.batch),
            "on" if r.learn else "off",
            str(r.devices),
            f"{r.steps_per_s:,.0f}",
            f"{r.steps_per_s * synapses:.3g}",
            f"{r.steps_per_s / ref_rate:,.0f}",
        )
    console.print(table)
    console.print(f"native kernel: {native_status}")
    by_key = {(r.path, r.batch, r.learn, r.devices): r.steps_per_s for r in results}
    for (path, batch, learn, devices), rate in by_key.items():
        what = f"{path} B={batch} plasticity {'on' if learn else 'off'}"
        if devices == 2 and (path, batch, learn, 1) in by_key:
            console.print(f"{what}: 2 devices / 1 = {rate / by_key[(path, batch, learn, 1)]:.2f}")
        if learn and (path, batch, False, devices) in by_key:
            ratio = by_key[(path, batch, False, devices)] / rate
            console.print(f"{path} B={batch} devices={devices}: fixed / plastic = {ratio:.2f}")
        if path == "native" and learn and ("jax", batch, True, devices) in by_key:
            ratio = rate / by_key[("jax", batch, True, devices)]
            console.print(f"B={batch} plastic, {devices} device(s): native / jax = {ratio:.2f}")
    return results
