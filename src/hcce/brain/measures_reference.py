"""Plain NumPy oracle of the measures (model.md §5): eq. (3)–(6), progress, lean, from a trace.

Written straight from docs/model.md §5 with obvious loops and float64, with no accumulator: it lists
the steps of each state, then averages. :mod:`hcce.brain.measures` (the on-the-fly path) must
match it. ``trace`` maps the world's ``info`` keys to arrays [steps]; ``activations`` maps an
agent to its excitatory activations [steps, N], row t paired with step t (see the timing note
of :mod:`hcce.brain.measures`). A trace without ``chose`` or ``rewarded`` (e.g. the rollout's
full trace) gets them derived from ``choice`` and ``correct_side``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hcce.brain.measures import MeasureConfig
from hcce.world.protocol import BOTH, DELAY, LEFT, NO_CHOICE, PARKED, RESPONSE, REWARD, RIGHT


def reference_pattern_measure(acts_u: np.ndarray, acts_v: np.ndarray, eps: float) -> float:
    """eq. (4)–(6) / (N/2) from the activations [steps, N] of the steps of state u and of v."""
    acts_u, acts_v = np.asarray(acts_u, np.float64), np.asarray(acts_v, np.float64)
    if len(acts_u) == 0 or len(acts_v) == 0:  # a state never occurred
        return 0.0
    n = acts_u.shape[1]
    p_u, p_v = acts_u.mean(axis=0), acts_v.mean(axis=0)  # p_l^u: mean over the state's steps
    contrast = 0.0
    for p in (p_u, p_v):
        m = p.mean()
        v = ((p - m) ** 2).mean()  # variance over the agent's neurons
        contrast += v / max(m, eps)
    u_over_v = sum(p_u[l] - p_v[l] for l in range(n) if p_u[l] > p_v[l])
    v_over_u = sum(p_v[l] - p_u[l] for l in range(n) if p_v[l] > p_u[l])
    return float(contrast * min(u_over_v, v_over_u) / (n / 2))


def _counted_side(correct_side: int, cue_side: int) -> int:
    """The side a pair counts for (eq. 3, lean): its correct arm; under `any`, its cue side."""
    return cue_side if correct_side == BOTH else correct_side


def reference_measures(
    trace: Mapping[str, np.ndarray],
    activations: Mapping[str, np.ndarray],
    config: MeasureConfig,
) -> dict[str, np.ndarray | float]:
    """The same keys as :func:`hcce.brain.measures.finalize`, from the whole trace."""
    tr = {k: np.asarray(v) for k, v in trace.items()}
    steps = len(tr["pair"])
    if "chose" not in tr:  # the choice is made at the step where it first appears in its pair
        new_pair = np.r_[True, tr["pair"][1:] != tr["pair"][:-1]]
        before = np.r_[NO_CHOICE, tr["choice"][:-1]]
        tr["chose"] = (tr["choice"] != NO_CHOICE) & (new_pair | (before == NO_CHOICE))
    if "rewarded" not in tr:
        c, side = tr["choice"], tr["correct_side"]
        tr["rewarded"] = (c != NO_CHOICE) & ((side == BOTH) | (c == side))
    n_pairs = config.n_pairs
    in_life = [t for t in range(steps) if 0 <= tr["pair"][t] < n_pairs]

    # Per-pair outcome: as it stands at the pair's last step; progress is the furthest reached.
    choice = np.full(n_pairs, NO_CHOICE)
    rewarded = np.zeros(n_pairs, bool)
    cue = np.full(n_pairs, -1)
    correct = np.full(n_pairs, -1)
    reward = np.zeros(n_pairs)
    prog = np.zeros(n_pairs)
    for p in range(n_pairs):
        idx = [t for t in in_life if tr["pair"][t] == p]
        if not idx:
            continue
        last = idx[-1]
        choice[p], rewarded[p] = tr["choice"][last], tr["rewarded"][last]
        cue[p], correct[p] = tr["cue_side"][last], tr["correct_side"][last]
        reward[p] = sum(float(tr["reward"][t]) for t in idx)
        prog[p] = max(float(tr["progress"][t]) for t in idx)

    # eq. (3): R over the pairs whose correct arm is left (right); under `any`, by cue side.
    r_side = {LEFT: 0.0, RIGHT: 0.0}
    for p in range(n_pairs):
        side = _counted_side(correct[p], cue[p])
        if side in r_side:
            r_side[side] += reward[p]
    r_left = r_side[LEFT] / (config.trials * config.reward_steps)
    r_right = r_side[RIGHT] / (config.trials * config.reward_steps)
    bumps = sum(int(bool(tr["bump"][t])) for t in in_life)
    e_tr = r_left * r_right * (1.0 - np.sqrt(min(bumps / config.lifetime_steps, 1.0))) ** 3

    # lean: the path's lateral position before the choice, signed towards the correct side.
    lean, lean_steps = 0.0, 0
    for t in in_life:
        if tr["phase"][t] in (REWARD, PARKED):
            continue
        side = _counted_side(tr["correct_side"][t], tr["cue_side"][t])
        if side in (LEFT, RIGHT):
            sign = 1.0 if side == RIGHT else -1.0
            lean += sign * float(tr["pos"][t][0]) / config.arm_reach
            lean_steps += 1
    lean = 0.5 + 0.5 * min(1.0, max(-1.0, lean / max(lean_steps, 1)))

    out: dict[str, np.ndarray | float] = {
        "E_tr": e_tr,
        "R_left": r_left,
        "R_right": r_right,
        "bumps": bumps,
        "progress": float(prog.mean()),
        "lean": lean,
        "correct_pairs": float(rewarded.mean()),
        "trial_correct": np.array(
            [rewarded[2 * i] and rewarded[2 * i + 1] for i in range(config.trials)]
        ),
        "pair_choice": choice,
        "pair_rewarded": rewarded,
        "pair_reward": reward,
        "pair_progress": prog,
        "pair_cue_side": cue,
        "pair_correct_side": correct,
    }

    def measure(agent: str, state_steps: dict[int, list[int]]) -> float:
        acts = np.asarray(activations[agent], np.float64)
        return reference_pattern_measure(
            acts[state_steps[LEFT]], acts[state_steps[RIGHT]], config.eps
        )

    if config.wm_agent is not None:  # eq. (4): states cue left/right; delay + response steps
        wm = {LEFT: [], RIGHT: []}
        for t in in_life:
            if tr["phase"][t] in (DELAY, RESPONSE) and tr["cue_side"][t] in (LEFT, RIGHT):
                wm[int(tr["cue_side"][t])].append(t)
        out["E_wm"] = measure(config.wm_agent, wm)

    if config.c_agent is not None:  # eq. (5): the pair's choice; its response steps
        c = {LEFT: [], RIGHT: []}
        for p in range(n_pairs):
            pending = []  # response steps of this pair whose state is not known yet
            for t in (t for t in in_life if tr["pair"][t] == p):
                if tr["phase"][t] == RESPONSE:
                    pending.append(t)
                if tr["chose"][t] and tr["choice"][t] in (LEFT, RIGHT):
                    c[int(tr["choice"][t])] += pending
                    pending = []  # (the world allows one choice per pair)
            # a pair without a choice: its pending steps are left out
        out["E_c"] = measure(config.c_agent, c)

    if config.r_agent is not None:  # eq. (6): the arm the reward is received in; reward steps
        r = {LEFT: [], RIGHT: []}
        for t in in_life:
            if tr["phase"][t] == REWARD and tr["choice"][t] in (LEFT, RIGHT):
                r[int(tr["choice"][t])].append(t)
        out["E_r"] = measure(config.r_agent, r)
    return out
