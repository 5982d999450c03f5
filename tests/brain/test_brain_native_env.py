"""The native env step (read-out, world, measures in native code): it follows the XLA step's
trajectory to float32 rounding over a short lifetime, its accumulators are the XLA reducer's
bit for bit on the steps it took, a whole lifetime in one call equals one call a step, its
packing round-trips, and it is refused where it cannot run."""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brain_cases import SPEC, WORLD, genomes, inputs

from hcce.brain import native_env
from hcce.brain.measures import MeasureConfig, finalize, init_accumulator, update
from hcce.brain.rollout import Reducer, RolloutConfig, lifetimes_jit, run_lifetimes
from hcce.neural import native
from hcce.neural.params import build_params, repeat_rows
from hcce.world.env import reset_batch
from hcce.world.protocol import NO_CHOICE, EnvParams, is_correct

NATIVE_OK, WHY = native.available()
needs_native = pytest.mark.skipif(not NATIVE_OK, reason=f"native kernel unavailable: {WHY}")

MCFG = MeasureConfig.for_world(WORLD, wm_agent="A", c_agent="SC", r_agent="A")
SIZES = {"A": 9, "SC": 4}
REDUCER = Reducer(
    init=lambda: init_accumulator(MCFG, SIZES),
    update=update,
    finalize=lambda acc: finalize(acc, MCFG),
)


# The accumulator itself, not the measures: finalize's arithmetic is XLA's in both loops.
RAW = replace(REDUCER, finalize=lambda acc: acc)


def _run(env: str, seed: int = 3, reducer: Reducer = REDUCER):
    params = build_params(SPEC, genomes(seed))
    keys, schedule, lesion = inputs()
    config = RolloutConfig(world=WORLD, backend="native", record=("A", "SC"), env=env)
    return jax.device_get(lifetimes_jit(params, keys, schedule, lesion, config, reducer, True))


@needs_native
def test_native_env_follows_the_xla_step() -> None:
    (red_x, (info_x, acts_x)), (red_n, (info_n, acts_n)) = _run("xla"), _run("native")
    moved = np.abs(np.diff(info_n["pos"], axis=0)).sum()
    assert moved > 1e-3
    np.testing.assert_allclose(info_n["pos"], info_x["pos"], atol=2e-5)
    np.testing.assert_allclose(info_n["heading"], info_x["heading"], atol=2e-5)
    for field in ("phase", "pair", "k", "choice", "cue_side", "correct_side", "bump"):
        np.testing.assert_array_equal(info_n[field], info_x[field], err_msg=field)
    np.testing.assert_allclose(acts_n["A"], acts_x["A"], atol=1e-4)
    for m in ("E_tr", "E_wm", "E_c", "E_r", "progress", "lean", "bumps", "correct_pairs"):
        np.testing.assert_allclose(red_n[m], red_x[m], rtol=1e-4, atol=1e-5, err_msg=m)


def _info_of(trace: dict) -> list[dict]:
    """The XLA step's ``info`` per step, rebuilt from a trace (what the measures read)."""
    k, choice = trace["k"], trace["choice"]
    before = np.concatenate([np.full_like(choice[:1], NO_CHOICE), choice[:-1]])
    chose = (choice != NO_CHOICE) & ((k == 0) | (before == NO_CHOICE))
    rewarded = np.asarray(is_correct(choice, trace["correct_side"]))
    steps = []
    for t in range(k.shape[0]):
        steps.append(
            {
                **{f: trace[f][t] for f in ("pair", "phase", "cue_side", "correct_side")},
                **{f: trace[f][t] for f in ("choice", "reward", "bump", "progress", "pos")},
                "chose": chose[t],
                "rewarded": rewarded[t],
                "pair_end": k[t] == WORLD.pair_steps - 1,
            }
        )
    return steps


@needs_native
def test_native_accumulators_are_the_xla_reducers_on_the_same_steps() -> None:
    native_acc, (info, acts) = _run("native", reducer=RAW)
    acc = jax.vmap(lambda _: REDUCER.init())(jnp.arange(acts["A"].shape[1]))
    step = jax.jit(jax.vmap(update))
    for t, record in enumerate(_info_of(info)):
        acc = step(acc, record, {a: acts[a][t] for a in ("A", "SC")})
    oracle = jax.device_get(acc)
    assert oracle.wm.sums.max() > 0 and oracle.bumps.max() > 0  # steps were measured
    jax.tree.map(np.testing.assert_array_equal, native_acc, oracle)


@needs_native
def test_a_lifetime_in_one_call_equals_one_call_a_step() -> None:
    # Without a trace the whole scan is one call (brain and env steps in C++); a trace takes
    # a brain call and an env call a step. The same arithmetic, so the same bits.
    params = build_params(SPEC, genomes(5))
    keys, schedule, lesion = inputs()
    config = RolloutConfig(world=WORLD, backend="native", record=("A", "SC"), env="native")
    whole, _ = jax.device_get(lifetimes_jit(params, keys, schedule, lesion, config, RAW, False))
    stepped, _ = jax.device_get(lifetimes_jit(params, keys, schedule, lesion, config, RAW, True))
    assert whole.wm.sums.max() > 0
    jax.tree.map(np.testing.assert_array_equal, whole, stepped)
    # and in scans of 2 robots one after the other (a robot's numbers are its own)
    split, _ = jax.device_get(
        lifetimes_jit(params, keys, schedule, lesion, replace(config, sub_batch=2), RAW, False)
    )
    jax.tree.map(np.testing.assert_array_equal, split, whole)


def _grouped_genomes(b: int = 32) -> dict[str, np.ndarray]:
    """Blocks of 8 as an epoch's batch has them: one genome; the same with its A->SC link
    varying; the same with every set on the covariance rule, its sensor links varying; all
    different (the tile path)."""
    base, varied = genomes(7, 1), genomes(8, b)
    out = {name: np.repeat(g, b, axis=0) for name, g in base.items()}
    out["A->SC"][8:16] = varied["A->SC"][8:16]
    for name in ("A", "SC"):
        out[name][16:24, 6:30:4] = 0.45  # rule 4 (covariance) in every set
    for name in ("distance->A", "light->A"):
        out[name][16:24] = varied[name][16:24]
    for name, g in out.items():
        g[24:] = varied[name][24:]
    return out


@needs_native
def test_a_lifetime_in_one_call_equals_one_call_a_step_on_both_paths() -> None:
    # A closed loop does each step's plasticity of the group path's agents (shared
    # structure) in the next step's drive pass, with their rules made once: still the bits
    # of a step alone, which learns at its end; the tile path's agents run beside them.
    # Robots start apart (a key each), so lanes differ.
    b = 32
    params = build_params(SPEC, _grouped_genomes(b))
    modes = np.asarray(native.native_params(params).modes)
    assert modes.any() and not modes.all()  # both paths run
    _, schedule, lesion = inputs(b=b)
    keys = jax.random.split(jax.random.key(4), b)
    config = RolloutConfig(world=WORLD, backend="native", record=("A", "SC"), env="native")
    whole, _ = jax.device_get(lifetimes_jit(params, keys, schedule, lesion, config, RAW, False))
    stepped, _ = jax.device_get(lifetimes_jit(params, keys, schedule, lesion, config, RAW, True))
    assert whole.wm.sums.max() > 0
    jax.tree.map(np.testing.assert_array_equal, whole, stepped)


@needs_native
@pytest.mark.parametrize("env", ["native", "xla"])
def test_repeated_assemblies_are_prepared_once_with_the_same_bits(env) -> None:
    # K assemblies over R lifetimes (an evaluation's rows): given as K rows, the rollout packs
    # each brain once and repeats it; given as the R K rows, it packs every row. The same
    # bits, on one device and split over two (each device's share holds whole repeats, or
    # cuts one: then the rows are repeated before the split).
    k, reps = 16, 4
    once = build_params(SPEC, _grouped_genomes(32))
    once = jax.tree.map(lambda x: x[16:32], once)  # group path on the first 8, tiles after
    rows = repeat_rows(once, reps)
    _, schedule, lesion = inputs(b=k * reps)
    keys = jax.random.split(jax.random.key(6), reps)
    config = RolloutConfig(world=WORLD, backend="native", record=("A", "SC"), env=env)
    want, _ = jax.device_get(lifetimes_jit(rows, keys, schedule, lesion, config, RAW, False))
    assert want.wm.sums.max() > 0
    got, _ = jax.device_get(lifetimes_jit(once, keys, schedule, lesion, config, RAW, False))
    jax.tree.map(np.testing.assert_array_equal, got, want)
    # in scans of 16: the brains prepared once for the batch and handed to the scans
    in16 = replace(config, sub_batch=16)
    scans, _ = jax.device_get(lifetimes_jit(once, keys, schedule, lesion, in16, RAW, False))
    jax.tree.map(np.testing.assert_array_equal, scans, want)
    if jax.local_device_count() >= 2:
        split, _ = jax.device_get(run_lifetimes(once, keys, schedule, lesion, config, RAW))
        jax.tree.map(np.testing.assert_array_equal, split, want)
        if env == "native":  # 3 repeats over 2 devices: a share of 24 rows cuts one
            keys3 = jax.random.split(jax.random.key(7), k * 3)
            s3, l3 = schedule[: k * 3], lesion[: k * 3]
            rows3 = repeat_rows(once, 3)
            want3, _ = jax.device_get(run_lifetimes(rows3, keys3, s3, l3, config, RAW))
            got3, _ = jax.device_get(run_lifetimes(once, keys3, s3, l3, config, RAW))
            jax.tree.map(np.testing.assert_array_equal, got3, want3)
    with pytest.raises(ValueError, match="cannot repeat"):
        lifetimes_jit(jax.tree.map(lambda x: x[:6], once), keys, schedule, lesion, config, RAW)


def test_native_packing_repeated_or_split_is_the_packing_of_those_rows() -> None:
    params = build_params(SPEC, _grouped_genomes(32))
    for k in (32, 12):  # whole groups of 8 (packed once), and not (packed as repeated)
        part = jax.tree.map(lambda x, k=k: x[:k], params)
        want = native.native_params(repeat_rows(part, 3), 8)
        got = native.native_params_repeated(part, 3, 8)
        assert got.layout == want.layout
        jax.tree.map(np.testing.assert_array_equal, got, want)
    assert np.asarray(native.native_params(params, 8).modes).any()
    # split in 2 batches of 16: each the packing of its rows alone; 8 batches of 4 would cut
    # the groups of 8 (None)
    whole = native.native_params(params, 8)
    pieces = native.split_native_params(whole, 2)
    for j in range(2):
        alone = native.native_params(
            jax.tree.map(lambda x, j=j: x[16 * j : 16 * (j + 1)], params), 8
        )
        assert jax.tree.map(lambda x, j=j: x[j], pieces).layout == alone.layout
        jax.tree.map(lambda a, b, j=j: np.testing.assert_array_equal(a[j], b), pieces, alone)
    assert native.split_native_params(native.native_params(params, 8), 8) is None


def test_packing_round_trips() -> None:
    keys, schedule, _ = inputs()
    _, env = reset_batch(keys, EnvParams(schedule), WORLD)
    env = replace(env, t=env.t + 7, choice=env.choice + 1, bump=~env.bump, progress=env.pos[:, 0])
    back = native_env.unpack_env(*native_env.pack_env(env), env)
    jax.tree.map(np.testing.assert_array_equal, back, env)
    assert jax.tree.map(lambda x: x.dtype, back) == jax.tree.map(lambda x: x.dtype, env)
    rng = np.random.default_rng(0)
    empty = init_accumulator(MCFG, SIZES, batch=4)
    acc = jax.tree.map(lambda x: jnp.asarray(rng.integers(0, 5, x.shape)).astype(x.dtype), empty)
    back = native_env.unpack_acc(*native_env.pack_acc(acc), acc)
    jax.tree.map(np.testing.assert_array_equal, back, acc)


def test_native_env_is_refused_where_it_cannot_run() -> None:
    with pytest.raises(ValueError, match="native brain"):
        RolloutConfig(world=WORLD, backend="jax", env="native")
    with pytest.raises(ValueError, match="'xla' or 'native'"):
        RolloutConfig(world=WORLD, backend="native", env="numpy")
