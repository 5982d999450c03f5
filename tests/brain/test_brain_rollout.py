"""The closed loop: both brain backends drive the same robots the same way; a silenced motor
agent stops the robot; the per-step record is consistent; a second call compiles nothing;
splitting the batch over host devices, or into scans run one after the other, changes no
number."""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brain_cases import SPEC, WORLD, genomes, inputs

from hcce.brain.backend import resolve_backend
from hcce.brain.rollout import (
    Reducer,
    RolloutConfig,
    device_threads,
    lifetimes_jit,
    run_lifetimes,
    split_devices,
    sub_batch_size,
)
from hcce.neural import native
from hcce.neural.params import build_params
from hcce.world.protocol import PARKED

NATIVE_OK, WHY = native.available()


def _run(backend, seed=1, lesion_agent=None, trace=True, reducer=None):
    params = build_params(SPEC, genomes(seed))
    keys, schedule, lesion = inputs()
    if lesion_agent is not None:
        lesion = lesion.at[:, [a.name for a in SPEC.agents].index(lesion_agent)].set(1.0)
    config = RolloutConfig(world=WORLD, backend=backend, record=("A",))
    return lifetimes_jit(params, keys, schedule, lesion, config, reducer, trace)


def test_jax_rollout_moves_robots_and_records_every_step() -> None:
    _, (info, acts) = _run("jax")
    steps = WORLD.lifetime_steps
    assert info["pos"].shape == (steps, 6, 2) and acts["A"].shape == (steps, 6, 9)
    moved = np.abs(np.diff(np.asarray(info["pos"]), axis=0)).sum()
    assert moved > 1e-3
    np.testing.assert_array_equal(info["k"][:, 0], np.tile(np.arange(WORLD.pair_steps), 2))


@pytest.mark.skipif(not NATIVE_OK, reason=f"native kernel unavailable: {WHY}")
def test_native_and_jax_backends_drive_alike() -> None:
    _, (info_j, acts_j) = _run("jax")
    _, (info_n, acts_n) = _run("native")
    np.testing.assert_allclose(acts_n["A"], acts_j["A"], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(info_n["pos"], info_j["pos"], rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(info_n["phase"], info_j["phase"])


def test_silenced_motor_agent_stops_the_robot() -> None:
    _, (info, _) = _run("jax", lesion_agent="SC")
    pos = np.asarray(info["pos"])
    for pair in range(2):  # within a pair the robot never leaves its start
        chunk = pos[pair * WORLD.pair_steps : (pair + 1) * WORLD.pair_steps]
        np.testing.assert_array_equal(chunk, np.broadcast_to(chunk[:1], chunk.shape))
    assert not np.any(np.asarray(info["phase"]) == PARKED)  # it never chose


def test_reducer_sees_every_step_and_second_call_compiles_nothing() -> None:
    count = Reducer(
        init=lambda: {"steps": jnp.zeros((), jnp.int32), "reward": jnp.zeros(())},
        update=lambda acc, info, acts: {
            "steps": acc["steps"] + 1,
            "reward": acc["reward"] + info["reward"],
        },
        finalize=lambda acc: acc,
    )
    out, record = _run("jax", seed=2, trace=False, reducer=count)
    assert record is None
    np.testing.assert_array_equal(out["steps"], WORLD.lifetime_steps)
    size = lifetimes_jit._cache_size()
    _run("jax", seed=3, trace=False, reducer=count)
    assert lifetimes_jit._cache_size() == size


def test_backend_names() -> None:
    assert resolve_backend("jax") == "jax"
    assert resolve_backend("auto") in ("jax", "native")
    with pytest.raises(ValueError, match="unknown brain backend 'cuda'"):
        resolve_backend("cuda")
    assert jax.default_backend() == "cpu"


def test_split_devices_keeps_key_groups_whole() -> None:
    assert split_devices(64, 1, 2) == 2  # one key: every part gets it
    assert split_devices(64, 2, 2) == 2  # one task per device
    assert split_devices(63, 1, 2) == 1  # uneven batch
    assert split_devices(60, 3, 2) == 1  # a key group would straddle two devices
    assert split_devices(60, 3, 3) == 3


@pytest.mark.parametrize("backend", ["jax", "native"])
@pytest.mark.parametrize("groups", [1, 2])
def test_split_over_host_devices_changes_nothing(backend, groups) -> None:
    if backend == "native" and not NATIVE_OK:
        pytest.skip(f"native kernel unavailable: {WHY}")
    assert jax.local_device_count() >= 2  # conftest exposes two host devices
    params = build_params(SPEC, genomes(3))
    keys, schedule, lesion = inputs()
    keys = jnp.stack([jax.random.key(s) for s in range(groups)])
    schedule = schedule.at[: schedule.shape[0] // 2].set(1)  # two strategies in one batch
    count = Reducer(
        init=lambda: jnp.zeros(()),
        update=lambda acc, info, acts: acc + info["reward"] + acts["A"].sum(),
        finalize=lambda acc: {"sum": acc},
    )
    config = RolloutConfig(world=WORLD, backend=backend, record=("A",))
    one = run_lifetimes(params, keys, schedule, lesion, config, count, True, devices=1)
    two = run_lifetimes(params, keys, schedule, lesion, config, count, True, devices=2)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(one[1][0]["pos"]).std(axis=1).max() > 0  # the robots differ


def test_device_threads_share_hcce_threads_over_devices(monkeypatch) -> None:
    # A Ray actor limits its kernel threads with HCCE_THREADS; split over host devices, the
    # rollout must share that number out, not the machine's cores.
    config = RolloutConfig(world=WORLD, backend="native")
    monkeypatch.setenv("HCCE_THREADS", "6")
    assert [device_threads(config, n) for n in (1, 2, 4, 8)] == [6, 3, 1, 1]
    assert device_threads(replace(config, threads=5), 2) == 5  # an explicit count wins


def test_sub_batch_size_divides_the_batch_and_keeps_key_groups_whole() -> None:
    native_cfg = RolloutConfig(world=WORLD, backend="native", threads=1)
    assert sub_batch_size(replace(native_cfg, threads=2), 64, 1, False) == 64  # threaded
    assert sub_batch_size(native_cfg, 64, 1, False) == 16  # the native default
    assert sub_batch_size(native_cfg, 64, 4, False) == 16  # 16 per key group
    assert sub_batch_size(native_cfg, 64, 8, False) == 16  # two whole groups of 8
    assert sub_batch_size(native_cfg, 64, 1, True) == 64  # a trace: one scan
    assert sub_batch_size(native_cfg, 40, 1, False) == 40  # 16 does not divide 40
    assert sub_batch_size(native_cfg, 16, 1, False) == 16
    assert sub_batch_size(replace(native_cfg, sub_batch=0), 64, 1, False) == 64
    assert sub_batch_size(replace(native_cfg, sub_batch=8), 48, 4, False) == 48  # 12 per group
    assert sub_batch_size(replace(native_cfg, sub_batch=6), 48, 4, False) == 6  # 2 per group
    assert sub_batch_size(RolloutConfig(world=WORLD, backend="jax"), 64, 1, False) == 64
    # the native closed loop keeps each group in cache itself: one call takes the batch,
    # unless asked otherwise, or ablated (an ablated rollout runs the XLA env step)
    native_env = replace(native_cfg, env="native")
    assert sub_batch_size(native_env, 64, 1, False) == 64
    assert sub_batch_size(replace(native_env, sub_batch=16), 64, 1, False) == 16
    assert sub_batch_size(replace(native_env, ablate=("world",)), 64, 1, False) == 16


@pytest.mark.parametrize("backend", ["jax", "native"])
@pytest.mark.parametrize("groups", [1, 2, 6])
def test_scans_of_sub_batches_change_nothing(backend, groups) -> None:
    if backend == "native" and not NATIVE_OK:
        pytest.skip(f"native kernel unavailable: {WHY}")
    b = 12
    params = build_params(SPEC, genomes(4, b))
    _, schedule, lesion = inputs(b=b)
    keys = jnp.stack([jax.random.key(s) for s in range(groups)])
    schedule = schedule.at[: b // 2].set(1)
    count = Reducer(
        init=lambda: jnp.zeros(()),
        update=lambda acc, info, acts: acc + info["reward"] + info["pos"].sum() + acts["A"].sum(),
        finalize=lambda acc: {"sum": acc, "last": acc * 0.5},
    )
    base = RolloutConfig(world=WORLD, backend=backend, record=("A",), sub_batch=0)
    whole, _ = lifetimes_jit(params, keys, schedule, lesion, base, count)
    # 6 per scan: within a key group (groups 1, 2) or whole groups of 2 (groups 6)
    parts, _ = lifetimes_jit(params, keys, schedule, lesion, replace(base, sub_batch=6), count)
    assert sub_batch_size(replace(base, sub_batch=6), b, groups, False) == 6
    for name in ("sum", "last"):
        np.testing.assert_array_equal(np.asarray(whole[name]), np.asarray(parts[name]))
    assert np.unique(np.asarray(whole["sum"])).size > 1  # the assemblies differ


def test_device_memory_budget_reads_an_accelerator_and_not_a_cpu() -> None:
    from types import SimpleNamespace

    from hcce.brain.rollout import device_memory_budget

    assert device_memory_budget() is None  # the test machine's CPU reports no memory to fill
    gpu = SimpleNamespace(platform="gpu", memory_stats=lambda: {"bytes_limit": 80_000_000_000})
    assert device_memory_budget(0.5, gpu) == 40_000_000_000
    bare = SimpleNamespace(platform="gpu", memory_stats=lambda: None)
    assert device_memory_budget(0.5, bare) is None


def test_each_ablation_leaves_out_its_part_alone() -> None:
    """``hcce bench``'s step shares time loops with one part left out: "measures" leaves the
    reducer at its start, "brain" the network at its first state while the robots still move
    (constant wheel speeds), "world" the robots where they started while the brain runs. The
    ablated loop returns its final carry (env, brain, obs), so nothing is dead code; scans of
    sub-batches (``lax.map``) return it too."""
    params = build_params(SPEC, genomes(5))
    keys, schedule, lesion = inputs()
    count = Reducer(
        init=lambda: jnp.zeros(()),
        update=lambda acc, info, acts: acc + 1.0,
        finalize=lambda acc: {"steps": acc},
    )
    base = RolloutConfig(world=WORLD, backend="jax", record=("A",), sub_batch=3)

    def run(*skip):
        return lifetimes_jit(params, keys, schedule, lesion, replace(base, ablate=skip), count)

    leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]  # noqa: E731
    _, (env_0, brain_0, _) = run("brain", "world")  # nothing moves: the start
    reduced, (env, _, _) = run("measures")
    assert np.all(np.asarray(reduced["steps"]) == 0)
    assert np.abs(np.asarray(env.pos) - np.asarray(env_0.pos)).max() > 1e-3  # robots moved
    _, (env_w, brain_w, _) = run("world")
    np.testing.assert_array_equal(np.asarray(env_w.pos), np.asarray(env_0.pos))
    changed = zip(leaves(brain_w), leaves(brain_0), strict=True)
    assert any(not np.array_equal(a, b) for a, b in changed)  # the brain still ran
    reduced, (_, brain_b, _) = run("brain")
    assert np.all(np.asarray(reduced["steps"]) == WORLD.lifetime_steps)
    for a, b in zip(leaves(brain_b), leaves(brain_0), strict=True):
        np.testing.assert_array_equal(a, b)  # the brain never stepped
