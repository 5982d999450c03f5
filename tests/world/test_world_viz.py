"""The maze/path figure (the building block of the paper's Figs. 5–6)."""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import numpy as np
import pytest

from hcce.viz.maze import plot_paths
from hcce.world import MazeConfig, WorldConfig, make_params, oracle_policy, rollout

CFG = WorldConfig(trials=1)


@functools.partial(jax.jit, static_argnames="config")
def _oracle(key, params, config):
    return rollout(key, params, oracle_policy(params, True, config), config)


def test_plot_paths_saves_a_non_blank_png(tmp_path: Path) -> None:
    import matplotlib.image

    _, trace = _oracle(jax.random.key(2), make_params(CFG, "os"), CFG)
    pos = np.asarray(trace["pos"]).reshape(CFG.n_pairs, CFG.pair_steps, 2)
    cues = np.asarray(trace["cue_side"]).reshape(CFG.n_pairs, -1)[:, 0]
    rewards = np.asarray(trace["choice"]).reshape(CFG.n_pairs, -1)[:, -1]
    fig = plot_paths(CFG.maze, list(pos), cues, rewards, labels=["pair 1", "pair 2"], title="OS")
    out = tmp_path / "paths.png"
    fig.savefig(out, dpi=60)
    img = matplotlib.image.imread(out)
    assert img.shape[0] > 100 and img.shape[1] > 100
    assert img[..., :3].std() > 0.05  # not blank
    # The two paths go to different arms (one cue each side, OS).
    assert np.sign(pos[0, -1, 0]) != np.sign(pos[1, -1, 0])


def test_plot_paths_into_given_axes_and_bad_sides() -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    path = np.array([[0.0, 0.05], [0.0, 0.5], [0.3, 0.67]])
    assert plot_paths(MazeConfig(), path, ["left"], ["right"], ax=ax) is fig
    with pytest.raises(ValueError, match="unknown side 'up'"):
        plot_paths(MazeConfig(), path, ["up"], [None])
    with pytest.raises(ValueError, match="one cue side and one reward side per path"):
        plot_paths(MazeConfig(), [path, path], [0], [1, 0])
