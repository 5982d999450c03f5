"""The delayed-response protocol (docs/model.md §4, §5) with scripted robots, against arithmetic."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hcce.world import (
    BOTH,
    LEFT,
    NO_CHOICE,
    PARKED,
    REWARD,
    RIGHT,
    SAMPLE,
    MazeConfig,
    SensorConfig,
    WorldConfig,
    make_params,
    oracle_policy,
    reset,
    rollout,
    step,
    step_key,
)
from hcce.world.sensors import MIRROR

CFG = WorldConfig()
QUIET = WorldConfig(sensors=SensorConfig(noise_sigma=0.0))
M, T = CFG.pair_steps, CFG.trials
KEY = jax.random.key(7)


@functools.partial(jax.jit, static_argnames=("correct", "config"))
def run_oracle(key, params, correct: bool, config: WorldConfig):
    return rollout(key, params, oracle_policy(params, correct, config), config)


@functools.partial(jax.jit, static_argnames="config")
def run_constant(key, params, action, config: WorldConfig):
    return rollout(key, params, lambda obs, state: action, config)


def per_pair(trace, name: str, config: WorldConfig = CFG) -> np.ndarray:
    value = np.asarray(trace[name])
    return value.reshape(config.n_pairs, config.pair_steps, *value.shape[1:])


def pair_outcome(trace, name: str, config: WorldConfig = CFG) -> np.ndarray:
    return per_pair(trace, name, config)[:, -1]  # a pair's last step reports its outcome


@pytest.mark.parametrize("strategy", ["ss", "os", "any"])
def test_a_robot_scripted_to_the_correct_arm_gets_ten_reward_steps_per_pair(strategy) -> None:
    state, trace = run_oracle(KEY, make_params(CFG, strategy), True, CFG)
    np.testing.assert_array_equal(per_pair(trace, "reward").sum(1), np.full(2 * T, 10.0))
    cue = pair_outcome(trace, "cue_side")
    expected = {"ss": cue, "os": 1 - cue, "any": cue}[strategy]
    np.testing.assert_array_equal(pair_outcome(trace, "choice"), expected)
    assert pair_outcome(trace, "rewarded").all()
    assert (per_pair(trace, "phase") == REWARD).sum(1).tolist() == [10] * (2 * T)
    assert int(state.bumps) == 0


@pytest.mark.parametrize("strategy", ["ss", "os"])
def test_a_robot_scripted_to_the_wrong_arm_gets_nothing(strategy) -> None:
    _, trace = run_oracle(KEY, make_params(CFG, strategy), False, CFG)
    assert float(np.asarray(trace["reward"]).sum()) == 0.0
    cue = pair_outcome(trace, "cue_side")
    wrong = {"ss": 1 - cue, "os": cue}[strategy]
    np.testing.assert_array_equal(pair_outcome(trace, "choice"), wrong)
    assert not pair_outcome(trace, "rewarded").any()
    phase = per_pair(trace, "phase")
    assert not (phase == REWARD).any()
    # Parked from the step after the choice to the pair's end, sensors all 0.
    chose = per_pair(trace, "chose").argmax(1)
    for p in range(2 * T):
        assert (phase[p, chose[p] + 1 :] == PARKED).all()
        assert (per_pair(trace, "obs")[p, chose[p] + 1 :] == 0).all()


def test_the_rewarded_arm_is_the_cue_side_in_ss_and_the_other_in_os() -> None:
    for strategy, rule in [("ss", lambda c: c), ("os", lambda c: 1 - c), ("any", None)]:
        _, trace = run_oracle(KEY, make_params(CFG, strategy), True, CFG)
        cue, correct = np.asarray(trace["cue_side"]), np.asarray(trace["correct_side"])
        if rule is None:
            assert (correct == BOTH).all()
        else:
            np.testing.assert_array_equal(correct, rule(cue))


def test_pairs_last_m_steps_and_a_lifetime_two_t_m() -> None:
    state, trace = run_oracle(KEY, make_params(CFG, "ss"), True, CFG)
    assert np.asarray(trace["k"]).shape == (2 * T * M,)
    np.testing.assert_array_equal(np.asarray(trace["k"]), np.tile(np.arange(M), 2 * T))
    np.testing.assert_array_equal(np.asarray(trace["pair"]), np.repeat(np.arange(2 * T), M))
    np.testing.assert_array_equal(np.asarray(trace["t"]), np.arange(2 * T * M))
    ends = np.asarray(trace["pair_end"])
    assert ends.sum() == 2 * T and (np.nonzero(ends)[0] % M == M - 1).all()
    assert bool(state.done) and int(state.t) == 2 * T * M


def test_done_only_after_the_last_step_and_nothing_moves_after() -> None:
    small = WorldConfig(trials=1, pair_steps=30)
    params = make_params(small, "ss")
    obs, state = reset(KEY, params, small)
    one_step = jax.jit(lambda k, s: step(k, s, jnp.float32([0.1, 0.12]), params, small))
    dones = []
    for t in range(2 * 30 + 3):
        obs, state, _, done, _ = one_step(step_key(KEY, t), state)
        dones.append(bool(done))
        if t == 2 * 30 - 1:
            final = state
    assert dones.index(True) == 2 * 30 - 1 and all(dones[2 * 30 - 1 :])
    assert int(state.t) == 60 and (np.asarray(obs) == 0).all()
    for after, at_end in zip(jax.tree.leaves(state), jax.tree.leaves(final), strict=True):
        np.testing.assert_array_equal(np.asarray(after), np.asarray(at_end))  # frozen


def test_the_cue_is_on_exactly_during_the_sample_steps() -> None:
    _, trace = run_oracle(KEY, make_params(QUIET, "ss"), True, QUIET)
    k = np.asarray(trace["k"])
    sample = k < CFG.cue_steps
    np.testing.assert_array_equal(np.asarray(trace["cue_on"]), sample)
    np.testing.assert_array_equal(np.asarray(trace["phase"]) == SAMPLE, sample)
    light = np.asarray(trace["obs"])[:, 8:16]
    assert (light[~sample] == 0).all()
    lit = per_pair({"x": light.max(1) > 0.05}, "x")
    assert lit[:, : CFG.cue_steps].all()  # the lamp is seen at every sample step


def test_reward_sensors_are_silent_outside_the_rewarded_area() -> None:
    _, trace = run_oracle(KEY, make_params(QUIET, "os"), True, QUIET)
    reward_obs = np.asarray(trace["obs"])[:, 16:24]
    in_reward = np.asarray(trace["phase"]) == REWARD
    assert (reward_obs[~in_reward] == 0).all()
    assert (reward_obs[in_reward].max(1) > 0.05).all()


def test_env_reward_readings_in_left_and_right_arms_are_mirror_images() -> None:
    still = WorldConfig(
        sensors=SensorConfig(noise_sigma=0.0), maze=MazeConfig(jitter_xy=0.0, jitter_heading_deg=0)
    )
    _, trace = run_oracle(KEY, make_params(still, "ss"), True, still)
    phase, obs = per_pair(trace, "phase", still), per_pair(trace, "obs", still)
    choice = pair_outcome(trace, "choice", still)
    at_reward = {}
    for p in range(still.n_pairs):
        k = int(np.argmax(phase[p] == REWARD))
        at_reward.setdefault(int(choice[p]), obs[p, k, 16:24])
    left, right = at_reward[LEFT], at_reward[RIGHT]
    np.testing.assert_allclose(left, right[MIRROR], atol=1e-4)
    assert np.abs(left - right).max() > 0.05


def test_progress_starts_at_zero_reaches_one_and_never_decreases() -> None:
    _, state = reset(KEY, make_params(CFG, "ss"), CFG)
    assert float(state.progress) == 0.0
    _, trace = run_oracle(KEY, make_params(CFG, "ss"), True, CFG)
    progress, chose = per_pair(trace, "progress"), per_pair(trace, "chose")
    assert (np.diff(progress, axis=1) >= 0).all()
    assert (progress[:, 0] <= 0.0144 / 0.875 + 1e-6).all()  # one step's worth at most
    for p in range(2 * T):
        k = int(np.argmax(chose[p]))
        assert (progress[p, :k] < 1).all() and (progress[p, k:] == 1).all()
    # A robot that stands still makes no progress and no choice: the pair is wrong.
    _, still = run_constant(KEY, make_params(CFG, "ss"), jnp.zeros(2), CFG)
    assert (np.asarray(still["progress"]) == 0).all()
    assert (pair_outcome(still, "choice") == NO_CHOICE).all()
    assert not pair_outcome(still, "rewarded").any()
    assert float(np.asarray(still["reward"]).sum()) == 0.0


def test_a_robot_driving_into_the_far_wall_counts_every_bump() -> None:
    state, trace = run_constant(KEY, make_params(CFG, "ss"), jnp.float32([0.144, 0.144]), CFG)
    bumps = np.asarray(trace["bump"])
    assert int(state.bumps) == bumps.sum() > 0
    assert (pair_outcome(trace, "choice") == NO_CHOICE).all()  # straight up misses both arms


def test_reward_steps_past_m_are_lost() -> None:
    short = WorldConfig(trials=1, pair_steps=75)
    _, trace = run_oracle(KEY, make_params(short, "ss"), True, short)
    chose = per_pair(trace, "chose", short).argmax(1)
    expected = np.minimum(10, short.pair_steps - 1 - chose)
    assert (expected < 10).all()  # the oracle needs ~69 steps: the reward is cut
    np.testing.assert_array_equal(per_pair(trace, "reward", short).sum(1), expected)


def test_a_reversal_schedule_switches_the_rewarded_arm_without_recompiling() -> None:
    run_oracle(KEY, make_params(CFG, "ss"), True, CFG)
    before = run_oracle._cache_size()
    reversal = make_params(CFG, ["ss"] * T + ["os"] * T)
    _, trace = run_oracle(KEY, reversal, True, CFG)
    assert run_oracle._cache_size() == before
    cue, choice = pair_outcome(trace, "cue_side"), pair_outcome(trace, "choice")
    np.testing.assert_array_equal(choice[:T], cue[:T])
    np.testing.assert_array_equal(choice[T:], 1 - cue[T:])
    assert per_pair(trace, "reward").sum() == 10 * 2 * T


def test_hold_steps_hold_the_robot_still_from_each_pairs_start() -> None:
    held = WorldConfig(trials=1, hold_steps=40)
    _, trace = run_oracle(KEY, make_params(held, "os"), True, held)
    pos = per_pair(trace, "pos", held)
    for p in range(held.n_pairs):
        assert (pos[p, :40] == pos[p, 0]).all() and (pos[p, 41] != pos[p, 0]).any()
    np.testing.assert_array_equal(per_pair(trace, "reward", held).sum(1), [10, 10])


def test_each_trial_has_one_cue_per_side_in_a_drawn_order() -> None:
    orders = []
    for seed in range(12):
        _, state = reset(jax.random.key(seed), make_params(CFG, "ss"), CFG)
        cues = np.asarray(state.cue_sides).reshape(T, 2)
        assert (cues.sum(1) == 1).all()
        orders.append(tuple(cues[:, 0]))
        _, again = reset(jax.random.key(seed), make_params(CFG, "ss"), CFG)
        np.testing.assert_array_equal(np.asarray(again.cue_sides), np.asarray(state.cue_sides))
    assert len(set(orders)) > 1
    first = np.array(orders)
    assert 0.2 < first.mean() < 0.8  # both orders occur


def test_the_robot_is_re_placed_at_a_jittered_start_at_each_pair() -> None:
    _, state = reset(KEY, make_params(CFG, "ss"), CFG)
    poses = np.asarray(state.start_poses)
    assert np.abs(poses[:, 0]).max() <= 0.01 and np.abs(poses[:, 1] - 0.05).max() <= 0.01
    assert np.abs(poses[:, 2] - np.pi / 2).max() <= np.deg2rad(5) + 1e-6
    assert len({tuple(p) for p in poses}) == 2 * T  # fresh jitter per pair
    _, trace = run_constant(KEY, make_params(CFG, "ss"), jnp.float32([0.05, 0.05]), CFG)
    # Step 0 of each pair starts from that pair's start pose: one straight step from it.
    pos0 = per_pair(trace, "pos")[:, 0]
    step = 0.05 * CFG.robot.dt * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], 1)
    np.testing.assert_allclose(pos0, poses[:, :2] + step, atol=1e-6)


def test_a_longer_stem_and_wider_corridors_are_a_config_change_only() -> None:
    big = WorldConfig(
        trials=1, maze=MazeConfig(stem_length=0.9, stem_width=0.2, arm_width=0.2, arm_reach=0.5)
    )
    _, trace = run_oracle(KEY, make_params(big, "os"), True, big)
    np.testing.assert_array_equal(per_pair(trace, "reward", big).sum(1), [10, 10])
    assert (np.asarray(trace["pos"])[:, 1].max()) > 0.9


def test_the_state_carries_what_each_steps_info_reports() -> None:
    from hcce.world import drive_to_arm
    from hcce.world.scripted import oracle_side

    small = WorldConfig(trials=1, pair_steps=100)
    params = make_params(small, ["os", "any"])

    @jax.jit
    def run(key):
        _, s0 = reset(key, params, small)

        def body(s, t):
            action = drive_to_arm(s, oracle_side(s, params), small)
            _, s_next, _, _, info = step(step_key(key, t), s, action, params, small)
            return s_next, (s, info)

        return jax.lax.scan(body, s0, jnp.arange(small.lifetime_steps))[1]

    states, infos = jax.tree.map(np.asarray, run(KEY))
    for name in ("phase", "cue_side", "correct_side", "reward", "k", "pair", "t"):
        np.testing.assert_array_equal(getattr(states, name), infos[name], err_msg=name)
    np.testing.assert_array_equal(states.bump[1:], infos["bump"][:-1])
    assert (states.correct_side[:100] == 1 - states.cue_side[:100]).all()  # os
    assert (states.correct_side[100:] == BOTH).all()  # any
    assert states.reward.sum() == 20
