"""Measures eq. (3)–(6) and progress (docs/model.md §5): hand-made traces whose answer is known by
arithmetic, checked on both the on-the-fly accumulator (jitted, scanned) and the NumPy oracle;
then the accumulator against the oracle on random traces and on real scripted world rollouts."""

from __future__ import annotations

from functools import partial

import brain_cases
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hcce.brain.measures import (
    RECORD_KEYS,
    MeasureConfig,
    finalize,
    init_accumulator,
    pattern_measure,
    scalar_names,
    update,
)
from hcce.brain.measures_reference import reference_measures, reference_pattern_measure
from hcce.brain.rollout import Reducer, RolloutConfig, lifetimes_jit
from hcce.neural.params import build_params
from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.env import take
from hcce.world.scripted import drive_to_arm, oracle_side, rollout

L, R, BOTH, NONE = P.LEFT, P.RIGHT, P.BOTH, P.NO_CHOICE
CFG = MeasureConfig(trials=2, pair_steps=20, reward_steps=10)  # 80 steps
SIZES = (("PFC", 4), ("PM", 4), ("VTA", 4))
CUE_STEPS, DELAY_STEPS = 2, 3  # hand traces: sample k 0-1, delay k 2-4, response from k 5
E = np.eye(4)
JUNK = np.ones(4)  # what a measure must not see outside its steps


def _scan_measures(trace, acts, config, sizes):
    """The on-the-fly path as the rollout uses it: init, update per step in a scan, finalize."""
    acc = init_accumulator(config, dict(sizes))

    def body(acc, x):
        return update(acc, *x), None

    acc, _ = jax.lax.scan(body, acc, (trace, acts))
    return finalize(acc, config)


run_acc = jax.jit(_scan_measures, static_argnames=("config", "sizes"))


def hand_trace(config, pairs, bumps_at=()):
    """A protocol-consistent per-step record, as the world's ``info`` (docs/model.md §4).

    Each pair: ``cue``, ``correct`` (L/R/BOTH), ``at`` (the step k of the choice, or None),
    ``side`` (the arm chosen), ``peak`` (furthest progress of a pair without choice).
    """
    m, rows = config.pair_steps, []
    for p, s in enumerate(pairs):
        choice, count = NONE, 0
        for k in range(m):
            good = choice != NONE and s["correct"] in (BOTH, choice)
            if choice != NONE:
                phase = P.REWARD if good and count < config.reward_steps else P.PARKED
            else:
                phase = P.SAMPLE if k < CUE_STEPS else P.DELAY
                phase = P.RESPONSE if k >= CUE_STEPS + DELAY_STEPS else phase
            count += phase == P.REWARD
            chose = s.get("at") == k
            choice = s["side"] if chose else choice
            ramp = k / (m - 1) if s.get("at") is None else min(1.0, k / s["at"])
            good = choice != NONE and s["correct"] in (BOTH, choice)
            progress = 1.0 if choice != NONE else s.get("peak", 0.5) * ramp
            row = dict(pair=p, phase=phase, cue_side=s["cue"], correct_side=s["correct"])
            row |= dict(choice=choice, chose=chose, rewarded=good, reward=float(phase == P.REWARD))
            row |= dict(bump=p * m + k in bumps_at, progress=progress, pair_end=k == m - 1)
            row |= dict(pos=(s.get("x", 0.0), 0.1 + 0.01 * k))  # lateral position x: lean
            rows.append(row)
    dtypes = dict(reward=np.float32, progress=np.float32, pos=np.float32)
    dtypes |= dict.fromkeys(("chose", "rewarded", "bump", "pair_end"), bool)
    return {key: np.array([r[key] for r in rows], dtypes.get(key, np.int32)) for key in RECORD_KEYS}


def hand_acts(trace, fns):
    """Activations [steps, 4] per agent from ``fn(row) -> [4]`` over the trace's rows (each row
    also holds its step ``t`` and the pair's final choice ``final``)."""
    final = final_choice(trace)
    rows = [
        {**{k: v[t] for k, v in trace.items()}, "t": t, "final": final[t]}
        for t in range(len(trace["pair"]))
    ]
    return {name: np.array([fn(r) for r in rows], np.float32) for name, fn in fns.items()}


def final_choice(trace):
    """Per step, the choice its pair ends with."""
    last = {p: trace["choice"][trace["pair"] == p][-1] for p in np.unique(trace["pair"])}
    return np.array([last[p] for p in trace["pair"]])


def both(trace, acts, config=CFG, sizes=SIZES):
    """(accumulator result, reference result) of one trace."""
    fast = jax.tree_util.tree_map(np.asarray, run_acc(trace, acts, config, sizes))
    return fast, reference_measures(trace, acts, config)


def check(trace, acts, expected, config=CFG, sizes=SIZES):
    fast, ref = both(trace, acts, config, sizes)
    for key, value in expected.items():
        np.testing.assert_allclose(fast[key], value, rtol=1e-6, atol=1e-7, err_msg=key)
        np.testing.assert_allclose(ref[key], value, rtol=1e-7, atol=1e-9, err_msg=key)
    return fast, ref


def flat(value=0.5):
    return {name: (lambda r, v=value: np.full(4, v)) for name, _ in SIZES}


# Pair 0: cue L, SS, chooses L at k=8 -> reward k=9..18 (10). Pair 1: cue R, chooses R late at
# k=14 -> reward k=15..19 only (5; steps past M are lost). Pair 2: cue R, chooses L: wrong, 0.
# Pair 3: cue L, chooses L at k=6 -> 10.
PAIRS = [
    dict(cue=L, correct=L, at=8, side=L),
    dict(cue=R, correct=R, at=14, side=R),
    dict(cue=R, correct=R, at=10, side=L),
    dict(cue=L, correct=L, at=6, side=L),
]


def test_e_tr_by_hand() -> None:
    # R_left = (10 + 10) / (T·10 = 20) = 1; R_right = 5 / 20 = 0.25; B = 5 bumps in 2·T·M = 80
    # steps: (1 − sqrt(5/80))^3 = (1 − 0.25)^3 = 0.421875; E_tr = 1 · 0.25 · 0.421875.
    trace = hand_trace(CFG, PAIRS, bumps_at={3, 4, 25, 47, 61})
    expected = dict(R_left=1.0, R_right=0.25, bumps=5, E_tr=0.10546875, correct_pairs=0.75)
    expected |= dict(trial_correct=[True, False], pair_choice=[L, R, L, L])
    expected |= dict(pair_rewarded=[True, True, False, True], pair_reward=[10, 5, 0, 10])
    check(trace, hand_acts(trace, flat()), expected)


def test_lean_by_hand() -> None:
    # Steps before the choice (sample, delay, response, the choice step included): 9, 15, 11, 7.
    # s·x: pair 0 (correct L) at x = −0.07: +0.07; pair 1 (R) at 0.035: +0.035; pair 2 (R) at
    # −0.035: −0.035; pair 3 (L) at 0: 0. Σ s·x / 0.35 = (9·0.07 + 15·0.035 − 11·0.035) / 0.35
    # = 2.2 over 42 steps; lean = 0.5 + 0.5 · 2.2 / 42. Steps after the choice (REWARD, PARKED)
    # sit at the same x and must not count.
    xs = (-0.07, 0.035, -0.035, 0.0)
    trace = hand_trace(CFG, [dict(p, x=x) for p, x in zip(PAIRS, xs, strict=True)])
    check(trace, hand_acts(trace, flat()), dict(lean=0.5 + 0.5 * 2.2 / 42))
    # A path that ignores the cue (the same x and choice step whatever the side): exactly 0.5;
    # under `any` the cue side signs it: leaning to the cue's side scores above 0.5.
    same = [dict(cue=c, correct=c, at=8, side=R, x=0.05) for c in (L, R, R, L)]
    trace = hand_trace(CFG, same)
    check(trace, hand_acts(trace, flat()), dict(lean=0.5))
    cued = [dict(cue=c, correct=BOTH, at=8, side=c, x=0.07 * (1 if c == R else -1)) for c in (L, R)]
    trace = hand_trace(CFG, cued * 2)
    check(trace, hand_acts(trace, flat()), dict(lean=0.6))


@pytest.mark.parametrize("off", [(), ("c_agent", "r_agent")])
def test_the_catalog_lists_exactly_the_scalars_finalize_returns(off) -> None:
    config = CFG if not off else MeasureConfig(**{**vars(CFG), **dict.fromkeys(off)})
    sizes = tuple((a, n) for a, n in SIZES if a in config.agents)
    trace = hand_trace(config, PAIRS)
    fast, ref = both(trace, hand_acts(trace, flat()), config, sizes)
    for out in (fast, ref):
        assert {k for k, v in out.items() if np.ndim(v) == 0} == set(scalar_names(config))


def test_one_hot_patterns_by_hand() -> None:
    # u lights neuron 0 at 1, v neuron 1: p^u = e0, m_u = 1/4, v_u = 1/4 − 1/16 = 3/16,
    # v_u/m_u = 3/4 (same for v): contrast 3/2; Σ(p^u − p^v)^+ = Σ(p^v − p^u)^+ = 1, min 1;
    # E = 3/2 / (N/2 = 2) = 0.75. Each measure sees it only on its own steps and states.
    trace = hand_trace(CFG, PAIRS)
    wm = lambda r: E[r["cue_side"]] if r["phase"] in (P.DELAY, P.RESPONSE) else JUNK  # noqa: E731
    c = lambda r: E[r["final"]] if r["phase"] == P.RESPONSE else JUNK  # noqa: E731
    vta = lambda r: E[r["choice"]] if r["phase"] == P.REWARD else JUNK  # noqa: E731
    check(trace, hand_acts(trace, dict(PFC=wm, PM=c, VTA=vta)), dict(E_wm=0.75, E_c=0.75, E_r=0.75))


def test_pattern_measure_by_hand() -> None:
    # p^u = [1, .5, 0, 0]: m = 3/8, v = (.625² + .125² + .375² + .375²)/4 = 0.171875, v/m = 11/24.
    # p^v = [0, .5, .5, 0]: m = 1/4, v = 1/16, v/m = 1/4 = 6/24. Contrast 17/24.
    # p^u − p^v = [1, 0, −.5, 0]: sums 1 and .5, min .5. E = 17/48, / (N/2) = 17/96.
    pu, pv = np.array([1, 0.5, 0, 0]), np.array([0, 0.5, 0.5, 0])
    counts = np.array([3, 5])
    sums = np.stack([pu * 3, pv * 5]).astype(np.float32)
    assert float(pattern_measure(jnp.asarray(sums), jnp.asarray(counts))) == pytest.approx(17 / 96)
    ref = reference_pattern_measure(np.tile(pu, (3, 1)), np.tile(pv, (5, 1)), 1e-6)
    assert ref == pytest.approx(17 / 96, rel=1e-12)
    # The maximum N/2: complementary halves at 1 (m = 1/2, v/m = 1/2 each, min sum N/2) -> 1.
    half = np.array([[1, 1, 0, 0], [0, 0, 1, 1]], np.float32)
    assert float(pattern_measure(jnp.asarray(half), jnp.array([1, 1]))) == pytest.approx(1.0)
    # A state never seen -> 0, whatever the other holds; identical patterns -> 0.
    assert float(pattern_measure(jnp.asarray(half), jnp.array([4, 0]))) == 0.0
    assert reference_pattern_measure(half[:1], np.zeros((0, 4)), 1e-6) == 0.0
    same = np.tile(np.array([0.2, 0.9, 0.4, 0.7], np.float32), (2, 1))
    assert float(pattern_measure(jnp.asarray(same * [[3], [7]]), jnp.array([3, 7]))) < 1e-6


def test_a_state_that_never_occurred_gives_zero() -> None:
    # All cues left: E_wm has no cue-right steps. No right choice: E_c and E_r have no v state.
    pairs = [dict(cue=L, correct=L, at=8, side=L)] * 4
    trace = hand_trace(CFG, pairs)
    rand = np.random.default_rng(0).random((80, 4), dtype=np.float32)
    check(trace, {n: rand for n, _ in SIZES}, dict(E_wm=0.0, E_c=0.0, E_r=0.0, R_right=0.0))


def test_identical_patterns_give_zero() -> None:
    # Every state and step sees the same pattern: p^u = p^v, both sums of differences are 0.
    trace = hand_trace(CFG, PAIRS)
    pattern = np.array([0.2, 0.9, 0.4, 0.7], np.float32)
    acts = {n: np.tile(pattern, (80, 1)) for n, _ in SIZES}
    fast, ref = both(trace, acts)
    for key in ("E_wm", "E_c", "E_r"):
        assert abs(fast[key]) < 1e-6 and abs(ref[key]) < 1e-12, key


def test_e_c_buffers_a_pair_until_its_choice() -> None:
    # Response steps are k = 5..12 in pairs 0, 1, 3 (choice at k = 12): neuron 0 (pair 0, 3)
    # or 1 (pair 1) at 1 on k = 5..8, 0 on k = 9..12, so only the whole buffer, assigned at the
    # choice, gives p^L = [.5, 0, 0, 0] and p^R = [0, .5, 0, 0]. Pair 2 has no choice: its
    # response steps (neuron 2 at 1) are left out and must not leak into pair 3.
    # m = 1/8, v = 1/16 − 1/64 = 3/64, v/m = 3/8 each: contrast 3/4; min sum .5; E = .375 / 2.
    pairs = [
        dict(cue=L, correct=L, at=12, side=L),
        dict(cue=R, correct=R, at=12, side=R),
        dict(cue=R, correct=R, at=None, side=None, peak=0.6),
        dict(cue=L, correct=L, at=12, side=L),
    ]
    trace = hand_trace(CFG, pairs)
    neuron = {0: 0, 1: 1, 2: 2, 3: 0}

    def pm(r):
        if r["phase"] != P.RESPONSE:
            return JUNK
        early = r["t"] % CFG.pair_steps <= 8
        return E[neuron[r["pair"]]] * (early or r["pair"] == 2)

    acts = hand_acts(trace, dict(PFC=lambda r: JUNK, PM=pm, VTA=lambda r: JUNK))
    fast, ref = check(
        trace, acts, dict(E_c=0.1875, correct_pairs=0.75, pair_choice=[L, R, NONE, L])
    )
    assert fast["pair_progress"][2] == pytest.approx(0.6)
    # The oracle derives `chose` and `rewarded` when a trace (the rollout's) lacks them.
    bare = {k: v for k, v in trace.items() if k not in ("chose", "rewarded")}
    for key, value in reference_measures(bare, acts, CFG).items():
        np.testing.assert_array_equal(value, ref[key], err_msg=key)


def test_e_r_counts_only_reward_steps() -> None:
    # VTA: neuron 0 while rewarded in the left arm, neuron 1 in the right; junk elsewhere,
    # including pair 2's parked steps after a wrong left choice. One-hot patterns: E_r = 0.75.
    trace = hand_trace(CFG, PAIRS)
    vta = lambda r: E[r["choice"]] if r["phase"] == P.REWARD else JUNK  # noqa: E731
    acts = hand_acts(trace, dict(PFC=lambda r: JUNK, PM=lambda r: JUNK, VTA=vta))
    check(trace, acts, dict(E_r=0.75))


def test_any_strategy_counts_rewards_by_cue_side() -> None:
    # `any`: both arms rewarded. The robot always goes left, yet R_right = reward over the
    # cue-right pairs = 20 / 20 = 1, so E_tr = 1 (no bumps). E_r (by arm) never sees the right.
    pairs = [dict(cue=c, correct=BOTH, at=8, side=L) for c in (L, R, R, L)]
    trace = hand_trace(CFG, pairs)
    acts = hand_acts(trace, flat())
    check(trace, acts, dict(R_left=1.0, R_right=1.0, E_tr=1.0, E_r=0.0, correct_pairs=1.0))


def test_progress_is_the_mean_of_each_pairs_furthest() -> None:
    # Furthest progress per pair: 1 (chose), .9 (reached at k = 5, then the running value
    # falls back, which must not lower it), .25, 0 -> mean 0.5375.
    pairs = [
        dict(cue=L, correct=L, at=8, side=R),
        dict(cue=R, correct=R, at=None, side=None, peak=0.5),
        dict(cue=R, correct=R, at=None, side=None, peak=0.25),
        dict(cue=L, correct=L, at=None, side=None, peak=0.0),
    ]
    trace = hand_trace(CFG, pairs)
    trace["progress"][25] = 0.9
    check(
        trace,
        hand_acts(trace, flat()),
        dict(progress=(1 + 0.9 + 0.25) / 4, pair_progress=[1, 0.9, 0.25, 0], E_tr=0.0),
    )


def test_switched_off_measures_are_absent_and_need_no_activations() -> None:
    config = MeasureConfig(trials=2, pair_steps=20, c_agent=None, r_agent=None)
    trace = hand_trace(config, PAIRS)
    fast, ref = both(trace, {"PFC": np.zeros((80, 4), np.float32)}, config, (("PFC", 4),))
    assert "E_wm" in fast and not {"E_c", "E_r"} & set(fast) and set(fast) == set(ref)
    with pytest.raises(KeyError, match="PM"):
        init_accumulator(CFG, {"PFC": 4})
    with pytest.raises(ValueError, match="trials"):
        MeasureConfig(trials=0)


def test_steps_past_the_lifetime_count_for_nothing() -> None:
    trace = hand_trace(CFG, PAIRS, bumps_at={3})
    acts = hand_acts(trace, flat())
    extra = {k: np.concatenate([v, v[:5]]) for k, v in trace.items()}
    extra["pair"][-5:] = CFG.n_pairs  # the world's pair index once the lifetime is over
    extra["bump"][-5:] = True
    extra_acts = {k: np.concatenate([v, np.ones((5, 4), np.float32)]) for k, v in acts.items()}
    a, _ = both(trace, acts)
    b, ref = both(extra, extra_acts)
    for key in a:
        np.testing.assert_allclose(b[key], a[key], rtol=1e-6, err_msg=key)
        np.testing.assert_allclose(ref[key], a[key], rtol=1e-5, atol=1e-7, err_msg=key)


# On-the-fly vs the reference on random and real traces.


def random_pairs(rng, config):
    pairs = []
    for _ in range(config.trials):
        for cue in rng.permutation([L, R]):
            strategy = rng.integers(3)
            correct = [cue, 1 - cue, BOTH][strategy]
            at = None if rng.random() < 0.25 else int(rng.integers(6, config.pair_steps))
            side = None if at is None else int(rng.integers(2))
            pairs.append(
                dict(cue=int(cue), correct=int(correct), at=at, side=side, peak=rng.random())
            )
    return pairs


def structured_acts(rng, trace, sizes):
    """Random activations in [0, 1] that lean on the states, so every E is far from 0."""
    out = {}
    for name, n in sizes:
        bias = rng.random((3, 3, n))  # by (cue side, the pair's final choice + 1)
        noise = rng.random((len(trace["pair"]), n))
        lean = bias[trace["cue_side"], final_choice(trace) + 1]
        out[name] = (0.6 * lean + 0.4 * noise).astype(np.float32)
    return out


def assert_match(fast, ref):
    assert set(fast) == set(ref)
    for key in ref:
        np.testing.assert_allclose(fast[key], ref[key], rtol=1e-5, atol=1e-7, err_msg=key)


def test_random_traces_match_the_reference() -> None:
    config = MeasureConfig(trials=3, pair_steps=30)
    sizes = (("PFC", 36), ("PM", 25), ("VTA", 16))
    rng = np.random.default_rng(7)
    for _ in range(6):
        bumps = set(rng.choice(180, 20, replace=False).tolist())
        trace = hand_trace(config, random_pairs(rng, config), bumps)
        fast, ref = both(trace, structured_acts(rng, trace, sizes), config, sizes)
        assert_match(fast, ref)


def test_batched_accumulators_under_vmap_match_one_by_one() -> None:
    # The rollout's use: init with a leading B axis, vmap(update) per step, vmap(finalize).
    rng = np.random.default_rng(3)
    traces = [hand_trace(CFG, random_pairs(rng, CFG), {int(rng.integers(80))}) for _ in range(3)]
    actss = [structured_acts(rng, t, SIZES) for t in traces]
    stack = lambda xs: {k: jnp.stack([x[k] for x in xs], 1) for k in xs[0]}  # noqa: E731

    @jax.jit
    def run(trace, acts):
        acc = init_accumulator(CFG, dict(SIZES), batch=3)
        body = lambda acc, x: (jax.vmap(update)(acc, *x), None)  # noqa: E731
        acc, _ = jax.lax.scan(body, acc, (trace, acts))
        return jax.vmap(finalize)(acc)

    out = run(stack(traces), stack(actss))
    for i in range(3):
        assert_match({k: np.asarray(v[i]) for k, v in out.items()}, both(traces[i], actss[i])[1])


WORLD = WorldConfig(trials=2)  # M = 200: time for the scripted driver to reach an end zone


@jax.jit
def _world_trace(key, schedule, modes):
    """A scripted lifetime; per pair: 0 correct arm, 1 wrong arm, 2 idle, 3 full speed ahead
    (no choice, bumps at the cross-corridor's far wall)."""
    params = P.EnvParams(schedule=schedule)

    def policy(obs, state):
        mode = take(modes, state.pair)
        side = oracle_side(state, params, True)
        arm = drive_to_arm(state, jnp.where(mode == 1, 1 - side, side), WORLD)
        ahead = jnp.full(2, WORLD.robot.v_max)
        return jnp.where(mode == 2, 0.0, jnp.where(mode == 3, ahead, arm))

    return rollout(key, params, policy, WORLD)[1]


@pytest.mark.parametrize(
    "strategy", ["ss", "os", "any", ["ss", "ss", "os", "os"]], ids=["ss", "os", "any", "reversal"]
)
def test_world_rollouts_match_the_reference(strategy) -> None:
    config = MeasureConfig.for_world(WORLD)
    sizes = (("PFC", 36), ("PM", 25), ("VTA", 16))
    schedule = jnp.asarray(P.strategy_schedule(strategy, WORLD))
    modes = jnp.array([0, 0, 3, 1])  # pairs 0, 1 (one cue each): both arms rewarded
    trace = jax.tree_util.tree_map(np.asarray, _world_trace(jax.random.key(5), schedule, modes))
    acts = structured_acts(np.random.default_rng(11), trace, sizes)
    fast, ref = both(trace, acts, config, sizes)
    assert_match(fast, ref)
    # Not vacuous: two correct choices, one pair without choice but with bumps, one wrong arm.
    assert list(fast["pair_choice"] != NONE) == [True, True, False, True]
    assert fast["bumps"] > 0 and fast["pair_progress"][2] < 1
    assert list(fast["pair_reward"][:2]) == [10, 10] and fast["E_tr"] > 0
    assert fast["E_wm"] > 0 and fast["E_c"] > 0 and fast["E_r"] > 0


def test_one_compiled_accumulator_serves_every_strategy() -> None:
    # The strategy (correct side per step) is data: SS-, OS- and `any`-like traces, one compile.
    rng = np.random.default_rng(1)
    sizes = []
    for correct in (L, R, BOTH):
        pairs = [dict(cue=c, correct=correct, at=8, side=L) for c in (L, R, R, L)]
        trace = hand_trace(CFG, pairs)
        run_acc(trace, structured_acts(rng, trace, SIZES), CFG, SIZES)
        sizes.append(run_acc._cache_size())
    assert sizes[0] == sizes[1] == sizes[2]


def test_the_closed_loop_reduction_matches_the_reference_on_its_own_trace() -> None:
    # The brain rollout's reducer (activations a(t+1) with step t's info) against the oracle
    # fed the same run's full trace: the on-the-fly path sees what the trace records.
    spec, world = brain_cases.SPEC, brain_cases.WORLD
    config = MeasureConfig.for_world(world, wm_agent="A", c_agent="SC", r_agent="A")
    n = {name: spec.agent(name).n_e for name in config.agents}
    reducer = Reducer(
        partial(init_accumulator, config, n), update, partial(finalize, config=config)
    )
    keys, schedule, lesion = brain_cases.inputs()
    run = RolloutConfig(world=world, backend="jax", record=config.agents)
    params = build_params(spec, brain_cases.genomes(1))  # one with bumps, E_wm > 0.01
    out, (info, acts) = lifetimes_jit(params, keys, schedule, lesion, run, reducer, True)
    column = lambda d, b: {k: np.asarray(v[:, b]) for k, v in d.items()}  # noqa: E731
    for b in range(brain_cases.B):
        ref = reference_measures(column(info, b), column(acts, b), config)
        assert_match({k: np.asarray(v[b]) for k, v in out.items()}, ref)
    assert np.asarray(out["E_wm"]).max() > 0.01 and np.asarray(out["bumps"]).max() > 0
