"""The native env step equals a plain NumPy float32 program-order oracle (env_reference.py) bit
for bit: on random states that reach every branch (phases, choices, pairs past the end,
lamps and reward lights, walls), and along lifetimes from the start driven by random motor
activity. What the native library promises is the same bits on every CPU and compiler; this
pins them to IEEE float32 operations in the source's order, whatever the build vectorises."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from brain_cases import SPEC, WORLD
from env_reference import F32, Constants, robot_step

from hcce.brain import native_env
from hcce.brain.measures import MeasureConfig, init_accumulator
from hcce.neural import native
from hcce.neural.native.step import tile_layout
from hcce.world.env import reset_batch
from hcce.world.maze import build_maze
from hcce.world.protocol import EnvParams

NATIVE_OK, WHY = native.available()
pytestmark = pytest.mark.skipif(not NATIVE_OK, reason=f"native kernel unavailable: {WHY}")

MCFG = MeasureConfig.for_world(WORLD, wm_agent="A", c_agent="SC", r_agent="A")
SIZES = {"A": 9, "SC": 4}
PAIRS = 2 * WORLD.trials


def _constants(batch: int) -> tuple[native_env.EnvConstants, int]:
    layout = tile_layout(SPEC, batch, 8)
    return native_env.env_constants(WORLD, SPEC, layout, MCFG), layout.n_acts


def _bits(x) -> np.ndarray:
    x = np.asarray(x)
    return x.view(np.uint32) if x.dtype == np.float32 else x


def _oracle(consts, acts, lesion, schedule, noise, packed):
    """The reference's step of every robot; inputs and outputs as numpy arrays."""
    env_f, env_i, acc_f, acc_i = (np.array(x) for x in packed)
    per_group = acts.shape[0] // noise.shape[0]
    parsed = Constants.parse(consts.world, consts.sizes, consts.readout)
    motor = parsed.z["motor_agent"]
    obs, record = [], []
    for b in range(acts.shape[0]):
        o, r = robot_step(
            parsed,
            acts[b],
            lesion[b, motor],
            schedule[b],
            noise[b // per_group],
            env_f[b],
            env_i[b],
            acc_f[b],
            acc_i[b],
        )
        obs.append(o)
        record.append(r)
    return (env_f, env_i, acc_f, acc_i), np.stack(obs), np.stack(record)


def _assert_same(native_out, oracle_out, what: str) -> None:
    (n_packed, n_obs, n_rec), (o_packed, o_obs, o_rec) = native_out, oracle_out
    names = ("env_f", "env_i", "acc_f", "acc_i", "obs", "record")
    for name, got, want in zip(
        names, (*n_packed, n_obs, n_rec), (*o_packed, o_obs, o_rec), strict=True
    ):
        got, want = np.asarray(got), np.asarray(want)
        bad = np.argwhere(_bits(got) != _bits(want))
        if bad.size:
            first = tuple(bad[0])
            where = f"{what}: {name} differs at {bad[:5].tolist()}"
            raise AssertionError(f"{where}: native {got[first]}, oracle {want[first]}")


def _random_states(rng: np.random.Generator, batch: int, n_acts: int):
    """States that reach every branch of a step, consistent or not (the oracle follows the
    code, not the protocol): anywhere in the maze's box, any phase, choice and pair."""
    walls = np.asarray(build_maze(WORLD.maze).walls, np.float64).reshape(-1, 2)
    lo, hi = walls.min(0), walls.max(0)
    f = np.zeros((batch, 5 + 3 * PAIRS), np.float32)
    f[:, 0:2] = rng.uniform(lo, hi, (batch, 2))
    f[:, 2] = rng.uniform(-np.pi, np.pi, batch)
    f[:, 3] = rng.uniform(0, 1, batch)
    f[:, 4] = rng.integers(0, 2, batch)
    poses = f[:, 5:].reshape(batch, PAIRS, 3)
    poses[..., :2] = rng.uniform(lo, hi, (batch, PAIRS, 2))
    poses[..., 2] = rng.uniform(-np.pi, np.pi, (batch, PAIRS))
    i = np.zeros((batch, 11 + PAIRS), np.int32)
    i[:, 0] = rng.integers(0, WORLD.lifetime_steps, batch)
    i[:, 0][: batch // 8] = WORLD.lifetime_steps - 1  # the lifetime's last step
    i[:, 1] = rng.integers(0, PAIRS + 1, batch)  # PAIRS: past the last pair
    i[:, 2] = rng.integers(0, WORLD.pair_steps, batch)
    i[:, 2][batch // 8 : batch // 4] = WORLD.pair_steps - 1  # a pair's last step
    i[:, 3] = rng.integers(0, 5, batch)
    i[:, 4] = rng.integers(-1, 2, batch)
    i[:, 5] = rng.integers(0, WORLD.reward_steps + 2, batch)
    i[:, 6] = rng.integers(0, 3, batch)
    i[:, 7] = rng.integers(0, 2, batch)
    i[:, 8:10] = rng.integers(0, 3, (batch, 2))
    i[:, 10] = rng.random(batch) < 0.1
    i[:, 11:] = rng.integers(0, 2, (batch, PAIRS))
    acc_f, acc_i = (np.array(x) for x in native_env.pack_acc(init_accumulator(MCFG, SIZES, batch)))
    acc_f[:] = rng.uniform(0, 3, acc_f.shape)
    acc_i[:] = rng.integers(0, 4, acc_i.shape)
    acts = rng.uniform(0, 1, (batch, n_acts)).astype(np.float32)
    acts[:4] = np.nan  # a NaN read-out: the wheels stand still
    lesion = (rng.random((batch, len(SPEC.agents))) < 0.2).astype(np.float32)
    schedule = rng.integers(0, 3, (batch, PAIRS)).astype(np.int32)  # SS, OS and any
    noise = rng.normal(0, 0.05, (batch // 2, 24)).astype(np.float32)
    return acts, lesion, schedule, noise, (f, i, acc_f, acc_i)


def test_native_env_step_is_the_oracle_on_random_states() -> None:
    batch = 96
    consts, n_acts = _constants(batch)
    rng = np.random.default_rng(11)
    for trial in range(3):
        acts, lesion, schedule, noise, packed = _random_states(rng, batch, n_acts)
        got = jax.device_get(native_env.env_step(consts, acts, lesion, schedule, noise, packed))
        _assert_same(got, _oracle(consts, acts, lesion, schedule, noise, packed), f"draw {trial}")


def test_native_env_step_is_the_oracle_along_lifetimes() -> None:
    batch, groups = 6, 2
    consts, n_acts = _constants(batch)
    rng = np.random.default_rng(5)
    schedule = np.array([[0, 1]] * 3 + [[1, 0]] * 3, np.int32)[:, :PAIRS]
    keys = jax.random.split(jax.random.key(2), groups)
    split = EnvParams(schedule=schedule.reshape(groups, -1, PAIRS))
    _, env = jax.vmap(lambda k, p: reset_batch(k, p, WORLD))(keys, split)
    env = jax.tree.map(lambda x: x.reshape(batch, *x.shape[2:]), env)
    packed = (*native_env.pack_env(env), *native_env.pack_acc(init_accumulator(MCFG, SIZES, batch)))
    packed = tuple(np.array(x) for x in packed)
    lesion = np.zeros((batch, len(SPEC.agents)), np.float32)
    step = jax.jit(lambda a, n, p: native_env.env_step(consts, a, lesion, schedule, n, p))
    moved = 0.0
    for t in range(WORLD.lifetime_steps + 2):  # and two steps after the end
        acts = rng.uniform(0, 1, (batch, n_acts)).astype(F32)
        noise = rng.normal(0, 0.05, (groups, 24)).astype(F32)
        want = _oracle(consts, acts, lesion, schedule, noise, packed)
        got = jax.device_get(step(acts, noise, packed))
        _assert_same(got, want, f"step {t}")
        moved += float(np.abs(got[0][0][:, :2] - packed[0][:, :2]).sum())
        packed = tuple(np.array(x) for x in got[0])
    assert moved > 0.1  # the robots drove
    assert packed[1][:, 10].all()  # and the lifetimes ended
