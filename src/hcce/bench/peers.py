"""``hcce bench peers``: the same plastic rate network in Brian2, side by side with ours.

The network is the stage-2 model's (docs/model.md §3: six cortical agents, twelve links, ~14k
synapses) with every synapse set on one Hebbian rule (plain Hebb, rule 1: Δw = (1−w)·x·y),
the rest of each genome random, fed constant random sensor readings. Brian2 gets it as a flat
list of synapses from the NumPy reference's decoding (:mod:`hcce.neural.reference`): per
synapse its pre- and postsynaptic neuron, its learning rate and a constant ``c = sign·gain /
|group|`` (a mean over a target's synapses of one set and link is a sum weighted by 1/count),
and per neuron its α, β and θ. One Brian2 time step is one network step, scheduled as ours
(docs/model.md §3.1–3.2): every source is read at t (``a_prev``), the drive summed, the rates
updated, then the weights learned with x at t and y at t + 1.

Both compute the same trajectory over 1,000 steps: the wheel speeds of every step (from the
motor agent's E activations) and every activation after the last step agree to a tolerance
(ours in float32, Brian2 in float64). Then network-steps/s of both on one core: Brian2 in
``cpp_standalone`` (the whole run one C++ program; its simulation loop timed, not the build),
``cython`` and ``numpy`` runtime modes; ours through the native kernel (one thread) for one
network and for a batch of 64.

Brian2 is the ``bench`` extra (``pip install 'hcce[bench]'``), imported only here.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console
from rich.table import Table

from hcce.bench.models import stage2_spec, tiny_spec
from hcce.bench.network import random_genomes
from hcce.bench.timing import best_time
from hcce.errors import HcceError
from hcce.neural import reference
from hcce.neural.network import motor_from_activity
from hcce.neural.spec import CORTICAL_GENOME_LENGTH, NetworkSpec

RULE = 1  # plain Hebb: (1 - w) x y
TOLERANCE = 1e-4  # float32 against float64 over a few hundred steps


@dataclass(frozen=True)
class Flat:
    """One assembly as neurons and synapses: what Brian2 is given."""

    n: int  # neurons: every agent's E then I, then the sensor inputs
    alpha: np.ndarray
    beta: np.ndarray
    theta: np.ndarray
    sensor: np.ndarray  # bool: a sensor input (its activation is the reading)
    pre: np.ndarray
    post: np.ndarray
    c: np.ndarray  # sign * gain / group size
    eta: np.ndarray
    w0: np.ndarray
    offsets: dict[str, tuple[int, int, int]]  # agent -> (first E, n_E, n_I)


def one_rule_genomes(spec: NetworkSpec, seed: int = 0) -> dict[str, np.ndarray]:
    """Random genomes of one assembly with every cortical set's rule gene on :data:`RULE`."""
    genomes = {k: v[0] for k, v in random_genomes(spec, 1, seed).items()}
    for agent in spec.agents:
        g = genomes[agent.name].copy()
        assert g.size == CORTICAL_GENOME_LENGTH
        g[[6 + 4 * s for s in range(6)]] = (RULE + 0.5) / 10  # rho = floor(10 gene)
        genomes[agent.name] = g
    return genomes


def flatten(spec: NetworkSpec, genomes: dict[str, np.ndarray]) -> Flat:
    """The reference's decoding of one assembly as flat neuron and synapse arrays."""
    net = reference.build(spec, genomes)
    offsets, index, start = {}, {}, 0
    alpha, beta, theta = [], [], []
    for ag in net.agents:
        n_e, n_i = len(ag.pos["E"]), len(ag.pos["I"])
        offsets[ag.name] = (start, n_e, n_i)
        index[(ag.name, "E")], index[(ag.name, "I")] = start, start + n_e
        for pop, size in (("E", n_e), ("I", n_i)):
            a, b, t = ag.genes["pops"][pop]
            alpha += [a] * size
            beta += [b] * size
            theta += [t] * size
        start += n_e + n_i
    for sensor in spec.sensors:
        index[(sensor.name, "E")] = start
        alpha += [0.0] * sensor.size
        beta += [1.0] * sensor.size
        theta += [0.0] * sensor.size
        start += sensor.size
    pre, post, c, eta, w0 = [], [], [], [], []
    for ag in net.agents:
        for s, (src, tgt) in enumerate(reference.SETS):
            st = ag.genes["sets"][s]
            if st["rule"] != RULE and st["eta"] > 0:
                raise HcceError(f"{ag.name} set {s} has rule {st['rule']}, expected {RULE}")
            sign = -1.0 if src == "I" else 1.0
            for n, syns in enumerate(ag.synapses[s]):
                groups: dict[int, list[int]] = {}
                for link, j in syns:
                    groups.setdefault(link, []).append(j)
                for link, js in groups.items():
                    source = ag.afferent[link][0] if src == "A" else ag.name
                    first = index[(source, "E" if src in ("A", "E") else "I")]
                    for j in js:
                        pre.append(first + j)
                        post.append(index[(ag.name, tgt)] + n)
                        c.append(sign * st["gain"] / len(js))
                        eta.append(st["eta"])
                        w0.append(st["w0"])
    sensor_mask = np.zeros(start, bool)
    sensor_mask[start - spec.n_sensor_inputs :] = True
    as_array = lambda x: np.asarray(x, np.float64)  # noqa: E731
    return Flat(start, as_array(alpha), as_array(beta), as_array(theta), sensor_mask,
                np.asarray(pre), np.asarray(post), as_array(c), as_array(eta), as_array(w0),
                offsets)  # fmt: skip


def flat_run(flat: Flat, sensors: np.ndarray, steps: int) -> np.ndarray:
    """The flat network stepped in NumPy, float64, as Brian2 is scheduled: rates ``[steps, n]``
    after each step (the check that :func:`flatten` is the model, without Brian2)."""
    a = np.zeros(flat.n)
    a[flat.sensor] = sensors
    w = flat.w0.copy()
    rate = ~flat.sensor
    out = np.empty((steps, flat.n))
    for t in range(steps):
        x = a[flat.pre]
        h = np.bincount(flat.post, flat.c * w * x, minlength=flat.n)
        sigma = 1 / (1 + np.exp(-flat.beta * (h - flat.theta)))
        a = np.where(rate, a + flat.alpha * (-a + sigma), a)
        w = np.clip(w + flat.eta * (1 - w) * x * a[flat.post], 0, 1)
        out[t] = a
    return out


def brian2_network(flat: Flat, sensors: np.ndarray, target: str | None):
    """The Brian2 network of ``flat`` (sensor readings fixed) and a monitor of every rate;
    ``target``: the runtime code generation target (None under a standalone device)."""
    import brian2 as b2

    if target is not None:
        b2.prefs.codegen.target = target
    b2.defaultclock.dt = 1 * b2.ms  # one step of the discrete map
    neurons = b2.NeuronGroup(
        flat.n,
        """a : 1
        a_prev : 1
        h : 1
        alpha : 1 (constant)
        beta : 1 (constant)
        theta : 1 (constant)
        model : 1 (constant)""",
    )
    neurons.alpha, neurons.beta, neurons.theta = flat.alpha, flat.beta, flat.theta
    neurons.model = (~flat.sensor).astype(float)  # 1: a rate neuron, 0: a sensor input
    a0 = np.zeros(flat.n)
    a0[flat.sensor] = sensors
    neurons.a = a0
    # sources read at t: every rate copied before the drive is summed (slot "start")
    neurons.run_regularly("a_prev = a", when="start")
    synapses = b2.Synapses(
        neurons,
        neurons,
        """w : 1
        c : 1 (constant)
        eta : 1 (constant)
        h_post = c * w * a_prev_pre : 1 (summed)""",
    )
    synapses.connect(i=flat.pre, j=flat.post)
    synapses.w, synapses.c, synapses.eta = flat.w0, flat.c, flat.eta
    # the summed drive runs in "groups"; then the rates, then learning with y at t + 1
    neurons.run_regularly(
        "a = a + model * alpha * (-a + 1 / (1 + exp(-beta * (h - theta))))",
        when="after_groups",
        order=0,
    )
    synapses.run_regularly(
        "w = clip(w + eta * (1 - w) * a_prev_pre * a_post, 0, 1)", when="after_groups", order=1
    )
    monitor = b2.StateMonitor(neurons, "a", record=True, when="end")
    return b2.Network(neurons, synapses, monitor), monitor


def brian2_run(
    flat: Flat, sensors: np.ndarray, steps: int, target: str
) -> tuple[np.ndarray, float]:
    """Rates ``[steps, n]`` after each step, and network-steps/s of a second, timed run."""
    import brian2 as b2

    net, monitor = brian2_network(flat, sensors, target)
    net.run(steps * b2.ms)  # the first run compiles the code objects
    rates = np.asarray(monitor.a).T.copy()
    net2, _ = brian2_network(flat, sensors, target)
    net2.run(1 * b2.ms)  # warm
    t0 = time.perf_counter()
    net2.run(steps * b2.ms)
    return rates, steps / (time.perf_counter() - t0)


def brian2_standalone(flat: Flat, sensors: np.ndarray, steps: int) -> tuple[np.ndarray, float]:
    """:func:`brian2_run` in Brian2's ``cpp_standalone`` mode: the whole run one compiled C++
    program (g++), timed by Brian2 itself (``device._last_run_time``: the simulation loop,
    not the build)."""
    import tempfile

    import brian2 as b2

    with tempfile.TemporaryDirectory() as folder:
        b2.set_device("cpp_standalone", directory=folder, build_on_run=True)
        try:
            net, monitor = brian2_network(flat, sensors, None)
            net.run(steps * b2.ms)
            rates = np.asarray(monitor.a).T.copy()
            seconds = float(b2.device._last_run_time)
        finally:
            b2.device.reinit()
            b2.set_device("runtime")
    return rates, steps / seconds


def ours(spec: NetworkSpec, genomes: dict, sensors: np.ndarray, steps: int, batch: int):
    """Our native kernel, one thread: per-step wheel speeds and final rates of assembly 0,
    and network-steps/s over ``batch`` copies of it."""
    from hcce.neural.native import native_init, native_params, native_simulate
    from hcce.neural.native.step import to_network_state
    from hcce.neural.params import build_params

    tiled = {k: np.tile(v, (batch, 1)) for k, v in genomes.items()}
    params = build_params(spec, tiled)
    nparams = native_params(params)
    nstate = native_init(nparams, params)
    seq = jnp.asarray(np.broadcast_to(sensors, (steps, batch, sensors.size)), jnp.float32)
    fn = jax.jit(native_simulate, static_argnames=("learn", "threads"))
    final, wheels = jax.block_until_ready(fn(nparams, nstate, seq, threads=1))
    rate = batch * steps / best_time(lambda: fn(nparams, nstate, seq, threads=1), repeats=3)
    state = to_network_state(nparams, final)
    acts = {name: tuple(np.asarray(x)[0] for x in pair) for name, pair in state.activations.items()}
    return np.asarray(wheels)[:, 0], acts, rate


def compare(spec: NetworkSpec, flat: Flat, rates: np.ndarray, wheels: np.ndarray, acts) -> dict:
    """Largest differences: per-step wheel speeds (Brian2's from its motor agent's E rates,
    read out as ours) and every rate after the last step."""
    first, n_e, _ = flat.offsets[spec.motor]
    theirs = np.asarray(motor_from_activity(spec, jnp.asarray(rates[:, first : first + n_e])))
    final = rates[-1]
    worst = 0.0
    for name, (e, i) in acts.items():
        s, ne, ni = flat.offsets[name]
        worst = max(worst, float(np.abs(final[s : s + ne] - e).max()))
        worst = max(worst, float(np.abs(final[s + ne : s + ne + ni] - i).max()))
    return {
        "wheels_max_abs_diff": float(np.abs(theirs - wheels).max()),
        "rates_max_abs_diff": worst,
        "wheel_range": float(np.abs(wheels).max()),
    }


def measure(quick: bool, targets: tuple[str, ...] | None = None) -> dict:
    try:
        import brian2  # noqa: F401
    except ImportError as exc:
        raise HcceError(
            f"hcce bench peers needs Brian2: pip install 'hcce[bench]' ({exc})"
        ) from None
    from hcce.neural.native import available

    ok, why = available()
    if not ok:
        raise HcceError(f"hcce bench peers compares with the native kernel: {why}")
    spec = tiny_spec() if quick else stage2_spec()
    steps = 50 if quick else 1000
    genomes = one_rule_genomes(spec)
    sensors = np.random.default_rng(1).random(spec.n_sensor_inputs)
    flat = flatten(spec, genomes)
    wheels, acts, one = ours(spec, genomes, sensors, steps, 1)
    batch = 8 if quick else 64
    _, _, many = ours(spec, genomes, sensors, steps, batch)
    out = {"steps": steps, "neurons": flat.n, "synapses": int(flat.pre.size),
           "rule": RULE, "hcce_native_b1": one, "hcce_native_batched": many, "batch": batch,
           "brian2": {}, "quick": quick}  # fmt: skip
    for target in targets or (("numpy",) if quick else ("cpp_standalone", "cython", "numpy")):
        if target == "cpp_standalone":
            rates, rate = brian2_standalone(flat, sensors, steps)
        else:
            rates, rate = brian2_run(flat, sensors, steps, target)
        diff = compare(spec, flat, rates, wheels, acts)
        out["brian2"][target] = {"network_steps_per_s": rate, **diff,
                                 "same": max(diff["wheels_max_abs_diff"],
                                             diff["rates_max_abs_diff"]) <= TOLERANCE}  # fmt: skip
    return out


def run(quick: bool = False, console: Console | None = None, as_json: bool = False) -> dict:
    out = measure(quick)
    if as_json:
        print(json.dumps(out))
        return out
    console = console or Console()
    title = (f"one plastic rate network ({out['neurons']} neurons, {out['synapses']:,} "
             f"synapses, rule {out['rule']}), {out['steps']} steps, one core")  # fmt: skip
    table = Table(title=title)
    for col in ("simulator", "network-steps/s", "x Brian2 (first mode)", "same trajectory"):
        table.add_column(col, justify="right")
    modes = list(out["brian2"].items())
    base = modes[0][1]["network_steps_per_s"]
    for target, r in modes:
        table.add_row(f"Brian2 ({target})", f"{r['network_steps_per_s']:,.0f}",
                      f"{r['network_steps_per_s'] / base:.2f}",
                      f"{'yes' if r['same'] else 'NO'} (wheels {r['wheels_max_abs_diff']:.1e}, "
                      f"rates {r['rates_max_abs_diff']:.1e})")  # fmt: skip
    batched = f"hcce native, B = {out['batch']} (per network)"
    for key, label in (("hcce_native_b1", "hcce native, B = 1"), ("hcce_native_batched", batched)):
        table.add_row(label, f"{out[key]:,.0f}", f"{out[key] / base:.1f}", "reference side")
    console.print(table)
    console.print(f"  tolerance {TOLERANCE:g} (hcce float32, Brian2 float64); Brian2 is one "
                  "network per simulation, hcce batches networks")  # fmt: skip
    return out
