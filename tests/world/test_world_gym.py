"""The Gymnasium env ``hcce/TMaze-v0`` (docs/model.md §4): checker, rendering, same numbers."""

from __future__ import annotations

import functools

import gymnasium as gym
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hcce.world import ENV_ID, WorldConfig, make_params, oracle_policy, register_envs, rollout
from hcce.world.gym_env import make_tmaze_env_class

SMALL = WorldConfig(trials=1, pair_steps=40)
MID = WorldConfig(trials=1, pair_steps=100)  # long enough for the oracle to reach an arm


@pytest.fixture(scope="module", autouse=True)
def _registered() -> None:
    register_envs()
    register_envs()  # idempotent


def test_the_env_passes_the_gymnasium_checker() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


def test_make_with_the_module_prefix_registers_on_import() -> None:
    env = gym.make("hcce.world.gym_env:hcce/TMaze-v0")
    assert env.unwrapped.spec.id == ENV_ID
    env.close()


def test_render_returns_a_non_blank_rgb_array() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 5  # walls, floor, zones, robot...
    robot_blue = np.all(frame == [40, 90, 220], axis=-1).sum()
    assert robot_blue > 100
    env.close()


def test_an_episode_is_one_lifetime_and_terminates_after_its_last_step() -> None:
    env = gym.make(ENV_ID, config=SMALL)
    obs, info = env.reset(seed=0, options={"strategy": "os"})
    assert obs.shape == (24,) and obs.dtype == np.float32
    terminated, n = False, 0
    while not terminated:
        obs, _, terminated, truncated, info = env.step(np.array([1.0, 0.9], np.float32))
        n += 1
        assert not truncated
        assert info["strategy"] == 1 and 0.0 <= info["progress"] <= 1.0
    assert n == SMALL.lifetime_steps and info["t"] == n - 1
    env.close()


@functools.partial(jax.jit, static_argnames="config")
def _oracle(key, params, config):
    return rollout(key, params, oracle_policy(params, True, config), config)


def test_the_gym_env_gives_the_functional_envs_numbers() -> None:
    key = jax.random.key(11)
    params = make_params(MID, "ss")
    _, trace = _oracle(key, params, MID)
    env = make_tmaze_env_class()(config=MID)
    obs, _ = env.reset(options={"strategy": "ss", "lifetime_key": key})
    np.testing.assert_array_equal(obs, np.asarray(trace["obs"][0]))
    actions = np.asarray(trace["action"]) / MID.robot.v_max  # the gym action is normalised
    total = 0.0
    for t in range(MID.lifetime_steps - 1):
        obs, reward, _, _, info = env.step(actions[t])
        total += reward
        np.testing.assert_allclose(obs, np.asarray(trace["obs"][t + 1]), atol=1e-6)
        assert info["phase"] == int(trace["phase"][t])
    assert total == 20.0  # the oracle's 10 reward steps in each of the 2 pairs


def test_bad_strategy_and_options_are_refused() -> None:
    cls = make_tmaze_env_class()
    with pytest.raises(ValueError, match="unknown strategy 'sideways'"):
        cls(strategy="sideways")
    env = cls(config=SMALL)
    with pytest.raises(ValueError, match="unknown strategy 'xx'"):
        env.reset(options={"strategy": "xx"})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"colour": "red"})
    with pytest.raises(ValueError, match="render_mode"):
        cls(render_mode="human")
