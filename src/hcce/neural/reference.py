"""Plain NumPy/float64 reference of the neural model, one assembly, loops over neurons.

Written straight from docs/model.md §3 as the oracle for the fast paths (the tests compare against
it, and ``hcce bench`` measures against it). It shares nothing with the fast path but the
spec classes: its own decoding, geometry, rules and step. Slow on purpose; keep it obvious.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hcce.neural.spec import NetworkSpec

SETS = (("A", "E"), ("E", "E"), ("I", "E"), ("A", "I"), ("E", "I"), ("I", "I"))


def rule_dw(rho: int, x: float, y: float, w: float) -> float:
    """The table of docs/model.md §3.2, one rule at a time."""
    if rho == 0:
        return 0.0
    if rho == 1:
        return (1 - w) * x * y
    if rho == 2:
        return w * (x - 1) * y + (1 - w) * x * y
    if rho == 3:
        return w * x * (y - 1) + (1 - w) * x * y
    if rho == 4:
        f = math.tanh(4 * (1 - abs(x - y)) - 2)
        return (1 - w) * f if f > 0 else w * f
    if rho == 5:
        return -w * x * y
    if rho == 6:
        return -w * x * (1 - y)
    if rho == 7:
        g = x * y * (2 * y - 1)
        return (1 - w) * g if g > 0 else w * g
    if rho == 8:
        return y * (x - y * w)
    if rho == 9:
        c = (2 * x - 1) * (2 * y - 1)
        return (1 - w) * c if c > 0 else w * c
    raise ValueError(f"no rule {rho}")


def decode_cortical(genes: np.ndarray, cfg) -> dict:
    """docs/model.md §3.3 for one genome of 36 genes."""
    g = [float(v) for v in genes]
    sets = []
    for s in range(6):
        rule_gene, eta_gene, gain_gene, w0_gene = g[6 + 4 * s : 10 + 4 * s]
        sets.append(
            {
                "radius": g[s] * cfg.radius_max,
                "rule": min(9, math.floor(10 * rule_gene)),
                "eta": cfg.eta_max * 10 ** (-cfg.eta_decades * (1 - eta_gene)),
                "gain": gain_gene * cfg.gain_max,
                "w0": w0_gene,
            }
        )
    pops = {}
    for k, pop in enumerate(("E", "I")):
        a, b, t = g[30 + 3 * k : 33 + 3 * k]
        lo_a, hi_a = cfg.alpha_range
        lo_b, hi_b = cfg.beta_range
        lo_t, hi_t = cfg.theta_range
        pops[pop] = (lo_a + a * (hi_a - lo_a), lo_b + b * (hi_b - lo_b), lo_t + t * (hi_t - lo_t))
    return {"sets": sets, "pops": pops}


def grid(cols: int, rows: int) -> list[tuple[float, float]]:
    return [((c + 0.5) / cols, (r + 0.5) / rows) for r in range(rows) for c in range(cols)]


@dataclass
class RefAgent:
    name: str
    pos: dict  # "E"/"I" -> list of (x, y)
    genes: dict
    afferent: list  # (source name, n) per link, in link order
    terminals: list  # per link: list of (x, y) or None if inactive
    synapses: list = field(default_factory=list)  # per set: per target n: list of (link, j)


@dataclass
class RefNet:
    spec: NetworkSpec
    agents: list


def build(spec: NetworkSpec, genomes: dict) -> RefNet:
    """Decode one assembly (genomes: name -> 1-D array) and list every synapse."""
    cfg = spec.config
    lo, hi = cfg.terminal_range
    agents = []
    for agent in spec.agents:
        ref = RefAgent(
            name=agent.name,
            pos={"E": grid(*agent.e_grid), "I": grid(*agent.i_grid)},
            genes=decode_cortical(genomes[agent.name], cfg),
            afferent=[],
            terminals=[],
        )
        for link in spec.links_onto(agent.name):
            n = spec.source_size(link.source)
            genes = genomes[link.name]
            terms = []
            for j in range(n):
                x, y = lo + genes[2 * j] * (hi - lo), lo + genes[2 * j + 1] * (hi - lo)
                terms.append((x, y) if 0 <= x <= 1 and 0 <= y <= 1 else None)
            ref.afferent.append((link.source, n))
            ref.terminals.append(terms)
        for s, (src, tgt) in enumerate(SETS):
            r = ref.genes["sets"][s]["radius"]
            per_target = []
            for n, p in enumerate(ref.pos[tgt]):
                found = []
                if src == "A":
                    for link, terms in enumerate(ref.terminals):
                        for j, t in enumerate(terms):
                            if t is not None and r > 0 and math.dist(p, t) <= r:
                                found.append((link, j))
                else:
                    for j, q in enumerate(ref.pos[src]):
                        if r > 0 and not (src == tgt and j == n) and math.dist(p, q) <= r:
                            found.append((0, j))
                per_target.append(found)
            ref.synapses.append(per_target)
        agents.append(ref)
    return RefNet(spec=spec, agents=agents)


def init(net: RefNet) -> dict:
    """Activations 0; a weight per existing synapse, keyed (set, n, link, j), at the set's w0."""
    state = {}
    for ag in net.agents:
        weights = {}
        for s in range(6):
            for n, syns in enumerate(ag.synapses[s]):
                for link, j in syns:
                    weights[(s, n, link, j)] = ag.genes["sets"][s]["w0"]
        state[ag.name] = {
            "E": [0.0] * len(ag.pos["E"]),
            "I": [0.0] * len(ag.pos["I"]),
            "w": weights,
        }
    return state


def outputs_at(net: RefNet, state: dict, sensors, lesion=None) -> dict:
    out, start = {}, 0
    for index, ag in enumerate(net.agents):
        silenced = lesion is not None and lesion[index] > 0
        out[ag.name] = [0.0 if silenced else a for a in state[ag.name]["E"]]
    for sensor in net.spec.sensors:
        out[sensor.name] = [float(v) for v in sensors[start : start + sensor.size]]
        start += sensor.size
    return out


def step(net: RefNet, state: dict, sensors, lesion=None) -> dict:
    """One synchronous step of docs/model.md §3.1–§3.2 (sources at t, learning with y at t+1)."""
    out = outputs_at(net, state, sensors, lesion)
    new_state = {}
    for ag in net.agents:
        pre = {"E": out[ag.name], "I": state[ag.name]["I"]}
        afferent = [out[name] for name, _ in ag.afferent]
        w = state[ag.name]["w"]
        drive = {"E": [0.0] * len(ag.pos["E"]), "I": [0.0] * len(ag.pos["I"])}
        for s, (src, tgt) in enumerate(SETS):
            sign = -1.0 if src == "I" else 1.0
            gain = ag.genes["sets"][s]["gain"]
            for n, syns in enumerate(ag.synapses[s]):
                if src == "A":  # a mean per link, summed over links
                    total = 0.0
                    for link in range(len(afferent)):
                        terms = [(lk, j) for lk, j in syns if lk == link]
                        if terms:
                            vals = [w[(s, n, lk, j)] * afferent[lk][j] for lk, j in terms]
                            total += sum(vals) / len(vals)
                elif syns:
                    vals = [w[(s, n, 0, j)] * pre[src][j] for _, j in syns]
                    total = sum(vals) / len(vals)
                else:
                    total = 0.0
                drive[tgt][n] += sign * gain * total
        new = {}
        for pop in ("E", "I"):
            alpha, beta, theta = ag.genes["pops"][pop]
            a = state[ag.name][pop]
            new[pop] = [
                a[n] + alpha * (-a[n] + 1 / (1 + math.exp(-beta * (drive[pop][n] - theta))))
                for n in range(len(a))
            ]
        new_w = {}
        for (s, n, link, j), weight in w.items():
            src, tgt = SETS[s]
            x = afferent[link][j] if src == "A" else pre[src][j]
            y = new[tgt][n]
            st = ag.genes["sets"][s]
            new_w[(s, n, link, j)] = min(
                1.0, max(0.0, weight + st["eta"] * rule_dw(st["rule"], x, y, weight))
            )
        new_state[ag.name] = {"E": new["E"], "I": new["I"], "w": new_w}
    return new_state


def motor(net: RefNet, state: dict, lesion=None) -> tuple[float, float]:
    """docs/model.md §3.5 readout of the motor agent's E outputs: (left, right) wheel speeds."""
    spec = net.spec
    index = [a.name for a in spec.agents].index(spec.motor)
    ag = net.agents[index]
    silenced = lesion is not None and lesion[index] > 0
    acts = [0.0 if silenced else a for a in state[ag.name]["E"]]
    speeds = []
    for is_left in (True, False):
        side = [(p, a) for p, a in zip(ag.pos["E"], acts, strict=True) if (p[0] < 0.5) == is_left]
        if spec.config.readout == "push_pull":
            fwd = [a for p, a in side if p[1] >= 0.5]
            bwd = [a for p, a in side if p[1] < 0.5]
            mean_f = sum(fwd) / len(fwd) if fwd else 0.0
            mean_b = sum(bwd) / len(bwd) if bwd else 0.0
            speeds.append(spec.config.v_max * (mean_f - mean_b))
        else:
            mean = sum(a for _, a in side) / len(side) if side else 0.0
            speeds.append(spec.config.v_max * (2 * mean - 1))
    return speeds[0], speeds[1]


def dense_weights(net: RefNet, state: dict, agent: str, s: int, n_source: int) -> np.ndarray:
    """Weights of set s as a dense ``[n_target, n_source]`` array (NaN where no synapse),
    columns in the fast path's order (afferent links concatenated)."""
    ag = next(a for a in net.agents if a.name == agent)
    offsets = np.cumsum([0] + [n for _, n in ag.afferent])
    src, tgt = SETS[s]
    out = np.full((len(ag.pos[tgt]), n_source), np.nan)
    for (ss, n, link, j), w in state[agent]["w"].items():
        if ss == s:
            out[n, (offsets[link] if src == "A" else 0) + j] = w
    return out
