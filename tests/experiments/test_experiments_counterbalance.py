"""Counterbalanced evaluation: a task's lifetimes in pairs with opposite first cues."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from experiment_cases import STAGE_1
from hcce.coevo.keys import lifetime_keys
from hcce.experiments.evaluator import Evaluator
from hcce.experiments.spec import ExperimentError, experiment_from_text
from hcce.world.config import WorldConfig
from hcce.world.protocol import counterbalanced_keys, cue_sides, first_cue


def _words(keys) -> np.ndarray:
    return np.asarray(jax.random.key_data(keys))


def _first(keys) -> np.ndarray:
    """First cue of each key, from the world's own cue sequence (the oracle)."""
    return np.asarray(_first_of_sequence(keys.reshape(-1))).reshape(keys.shape)


_first_of_sequence = jax.jit(jax.vmap(lambda k: cue_sides(k, WorldConfig())[0]))


def test_first_cue_is_the_first_of_the_cue_sequence() -> None:
    keys = jax.random.split(jax.random.key(5), 16)
    np.testing.assert_array_equal(jax.vmap(first_cue)(keys), _first(keys))
    assert 0 < _first(keys).sum() < 16  # both sides occur


@pytest.mark.parametrize("lifetimes", [2, 4, 5])
def test_each_pair_of_lifetimes_starts_on_opposite_cues(lifetimes: int) -> None:
    """Over many epochs' keys: every (2k, 2k+1) pair has opposite first cues; lifetime 2k and
    an odd count's last lifetime keep their keys; an odd lifetime that already differed too."""
    kept_odd = changed = 0
    for epoch in range(12):
        keys = lifetime_keys(jax.random.fold_in(jax.random.key(7), epoch), 2, lifetimes)
        out = counterbalanced_keys(keys)
        before, after = _first(keys), _first(out)
        pairs = lifetimes // 2
        assert (after[:, 0 : 2 * pairs : 2] != after[:, 1 : 2 * pairs : 2]).all()
        np.testing.assert_array_equal(_words(out)[:, ::2], _words(keys)[:, ::2])
        same = (_words(out) == _words(keys)).all(-1)[:, 1 : 2 * pairs : 2]
        differed = before[:, 0 : 2 * pairs : 2] != before[:, 1 : 2 * pairs : 2]
        np.testing.assert_array_equal(same, differed)  # re-keyed exactly where needed
        kept_odd += int(same.sum())
        changed += int((~same).sum())
        if lifetimes % 2:
            np.testing.assert_array_equal(_words(out)[:, -1], _words(keys)[:, -1])
    assert kept_odd and changed  # both cases were exercised


def test_a_re_keyed_lifetime_is_the_first_fold_in_whose_cue_differs() -> None:
    """By hand for one pair: fold_in(key, j) for j = 1, 2, ... until the first cue differs."""
    for epoch in range(40):
        keys = lifetime_keys(jax.random.fold_in(jax.random.key(11), epoch), 1, 2)
        a, b = keys[0, 0], keys[0, 1]
        if int(first_cue(a)) != int(first_cue(b)):
            continue
        j = 1
        while int(first_cue(jax.random.fold_in(b, j))) == int(first_cue(a)):
            j += 1
        expected = _words(jax.random.fold_in(b, j))
        np.testing.assert_array_equal(_words(counterbalanced_keys(keys))[0, 1], expected)
        return
    pytest.fail("no epoch drew equal first cues")


def test_the_evaluator_lives_the_counterbalanced_keys_and_off_changes_nothing() -> None:
    on = experiment_from_text(
        STAGE_1.replace("[evaluation]", "[evaluation]\nlifetimes = 2\ncounterbalance = true"), "s1"
    )
    off = experiment_from_text(STAGE_1.replace("[evaluation]", "[evaluation]\nlifetimes = 2"), "s1")
    batch = {n: np.zeros((3, d)) for n, d in on.model.genome_lengths().items()}
    key = jax.random.key(4)
    expected = lifetime_keys(key, len(on.tasks), 2)
    keys_on = Evaluator(on, "jax", lifetimes=2)._arguments(batch, key)[1]
    keys_off = Evaluator(off, "jax", lifetimes=2)._arguments(batch, key)[1]
    np.testing.assert_array_equal(_words(keys_off), _words(expected.reshape(-1)))
    np.testing.assert_array_equal(
        _words(keys_on), _words(counterbalanced_keys(expected)).reshape(-1, 2)
    )


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("counterbalance = 1", "counterbalance must be true or false, got 1"),
        ("counterbalance = true", "lifetimes must be even, got 1"),
        ("lifetimes = 3\ncounterbalance = true", "lifetimes must be even, got 3"),
    ],
)
def test_bad_counterbalance_settings_are_one_line_errors(setting: str, message: str) -> None:
    text = STAGE_1.replace("[evaluation]", f"[evaluation]\n{setting}")
    with pytest.raises(ExperimentError, match=message) as info:
        experiment_from_text(text, "s1.toml")
    assert "\n" not in str(info.value)
