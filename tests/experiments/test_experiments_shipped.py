"""The champions shipped in the package still do what they were evolved for, on fresh
lifetimes (replay seeds no epoch used): a regression test of the whole closed loop."""

from __future__ import annotations

import numpy as np

from hcce import store
from hcce.experiments import replay as rp


def test_shipped_champions_are_listed() -> None:
    # named after the experiments that made them; the older name an alias
    assert {"motor", "wm-ss", "wm-os", "redesign-pm-t12"} <= set(store.shipped_champions())
    for name in store.shipped_champions():
        assert store.load_champion(name).experiment == name
    assert store.load_champion("redesign").source == store.load_champion("redesign-pm-t12").source


def test_motor_champion_reaches_an_arm_in_every_pair() -> None:
    result = rp.replay(rp.load("motor"), "any", lifetimes=3, seed=11, trace=False)
    assert np.all(result.measures["correct_pairs"] == 1.0)  # `any`: every arm is rewarded
    assert np.all(result.measures["bumps"] == 0)


def test_wm_ss_champion_answers_every_pair_from_memory() -> None:
    champ = rp.load("wm-ss")
    same = rp.replay(champ, "ss", lifetimes=3, seed=12, trace=False)
    assert same.trial_correct.all()  # the stage-1 criterion: >= 95% of pairs (here all)
    assert np.all(same.measures["E_wm"] > 0.5)  # random assemblies: ~0.0004
    other = rp.replay(champ, "os", lifetimes=3, seed=12, trace=False)
    assert not other.trial_correct.any()  # under OS rewards it keeps its inborn answer


def test_wm_os_champion_answers_every_pair_from_memory() -> None:
    champ = rp.load("wm-os")
    opposite = rp.replay(champ, "os", lifetimes=3, seed=13, trace=False)
    assert opposite.trial_correct.all()  # the stage-1 criterion: >= 95% of pairs (here all)
    assert np.all(opposite.measures["E_wm"] > 0.5)
    other = rp.replay(champ, "ss", lifetimes=3, seed=13, trace=False)
    assert not other.trial_correct.any()  # under SS rewards it keeps its inborn answer


def test_redesign_champion_learns_both_strategies_from_reward() -> None:
    # The stage-2 criterion: one structure, the reward decides; from the third trial on correct in
    # >= 90% of 50 lifetimes (docs/reproduction.md: OS 94%, SS 100% at the paper's T = 6).
    champ = rp.with_trials(rp.load("redesign"), 6)
    from_third = {}
    for task in ("os", "ss"):
        result = rp.replay(champ, task, lifetimes=8, seed=14, trace=False)
        from_third[task] = result.trial_correct[:, 2:].all(1).mean()
        assert not result.trial_correct[:, 0].all()  # trial 1 is a guess: it has to learn
    assert from_third["os"] >= 0.75 and from_third["ss"] >= 0.75
    silenced = rp.replay(champ, "os", lifetimes=8, seed=14, lesion=("VTA",), trace=False)
    assert silenced.trial_correct[:, 2:].all(1).mean() <= 0.25  # no reward signal: no switch
