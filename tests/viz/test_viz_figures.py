"""Figure functions on small known inputs: heat maps, state patterns, the structure figure,
fitness and measures figures."""

from __future__ import annotations

import numpy as np
import pytest

from hcce.experiments.summary import Node
from hcce.neural.geometry import grid_positions
from hcce.neural.spec import AgentSpec, LinkSpec, NetworkSpec, SensorSpec
from hcce.viz.activity import heatmap_figure, state_patterns, to_grid
from hcce.viz.fitness import fitness_figure, measures_figure
from hcce.viz.html import page, png_data_uri
from hcce.viz.species import layout, species_tree_figure
from hcce.viz.structure import network_structure, structure_figure
from hcce.world.protocol import DELAY, LEFT, NO_CHOICE, RESPONSE, REWARD, RIGHT, SAMPLE


@pytest.mark.parametrize("grid", [(3, 2), (4, 4), (5, 3)])
def test_heatmap_puts_the_maximum_on_its_neuron(grid: tuple[int, int]) -> None:
    cols, rows = grid
    n = cols * rows
    for neuron in (0, n - 1, n // 2 + 1 if n > 2 else 0):
        values = np.full(n, 0.1)
        values[neuron] = 0.9
        fig = heatmap_figure({"left": values, "right": values[::-1]}, grid)
        image = fig.axes[0].images[0]
        row, col = np.unravel_index(np.argmax(image.get_array()), (rows, cols))
        assert (row, col) == divmod(neuron, cols)
        # with origin "lower" on the unit square, that cell's centre is the neuron's position
        x0, x1, y0, y1 = image.get_extent()
        centre = (x0 + (col + 0.5) * (x1 - x0) / cols, y0 + (row + 0.5) * (y1 - y0) / rows)
        assert np.allclose(centre, grid_positions(grid)[neuron])
        assert image.origin == "lower"
        # the difference panel: right - left, of the same grid
        diff = fig.axes[2].images[0].get_array()
        assert np.allclose(diff, to_grid(values[::-1] - values, grid))


def test_heatmap_of_a_state_that_never_occurred() -> None:
    fig = heatmap_figure({"left": (None, 0), "right": (np.ones(4), 7)}, (2, 2))
    assert not fig.axes[0].images and "never" in fig.axes[0].texts[0].get_text()
    assert fig.axes[1].get_title() == "right (7 steps)"
    with pytest.raises(ValueError, match="do not fill a 2x2 grid"):
        to_grid(np.ones(5), (2, 2))


def _trace() -> tuple[dict, dict]:
    """One lifetime of 8 steps, 2 pairs, 2 neurons; activations = step index."""
    phase = [SAMPLE, DELAY, RESPONSE, REWARD, SAMPLE, DELAY, RESPONSE, REWARD]
    pair = [0, 0, 0, 0, 1, 1, 1, 1]
    cue = [LEFT] * 4 + [RIGHT] * 4
    choice = [NO_CHOICE, NO_CHOICE, RIGHT, RIGHT, NO_CHOICE, NO_CHOICE, LEFT, LEFT]
    steps = np.arange(8, dtype=float)
    act = np.stack([steps, 10 * steps], axis=-1)[:, None, :]  # [8, 1, 2]
    col = lambda v: np.asarray(v)[:, None]  # noqa: E731
    trace = {"phase": col(phase), "pair": col(pair), "cue_side": col(cue),
             "choice": col(choice), "act/P": act}  # fmt: skip
    return trace, {"pair_choice": np.array([[RIGHT, NO_CHOICE]])}


def test_state_patterns_follow_the_measures_states() -> None:
    trace, pairs = _trace()
    wm = state_patterns(trace, pairs, "P", "wm")  # cue side, delay + response steps
    assert wm["left"][1] == 2 and np.allclose(wm["left"][0], [1.5, 15])
    assert wm["right"][1] == 2 and np.allclose(wm["right"][0], [5.5, 55])
    c = state_patterns(trace, pairs, "P", "choice")  # pair 1 made no choice: left out
    assert c["right"][1] == 1 and np.allclose(c["right"][0], [2, 20])
    assert c["left"] == (None, 0)
    r = state_patterns(trace, pairs, "P", "reward")  # arm of the reward, reward steps
    assert np.allclose(r["right"][0], [3, 30]) and np.allclose(r["left"][0], [7, 70])
    with pytest.raises(ValueError, match="no activations of 'Q'"):
        state_patterns(trace, pairs, "Q")


def _spec() -> NetworkSpec:
    return NetworkSpec(
        agents=(AgentSpec("X", (3, 3), (2, 1)), AgentSpec("Y", (2, 2), (1, 1))),
        links=(LinkSpec("s", "X"), LinkSpec("X", "Y"), LinkSpec("s", "Y")),
        sensors=(SensorSpec("s", 4),),
    )


def _genomes(rng: np.random.Generator) -> dict[str, np.ndarray]:
    spec = _spec()
    genomes = {name: rng.uniform(size=n) for name, n in spec.genome_lengths().items()}
    # terminals: gene 0 -> -0.25 (off the plane), 0.5 -> 0.5 (on it)
    genomes["s->X"] = np.array([0.5, 0.5, 0.0, 0.5, 0.3, 0.7, 0.5, 1.0])  # 2 active of 4
    genomes["X->Y"] = np.full(18, 0.5)  # 9 of 9
    genomes["X->Y"][[0, 5]] = [1.0, 0.0]  # neurons 0 and 2 off the plane: 7 of 9
    genomes["s->Y"] = np.zeros(8)  # none
    return genomes


def test_structure_figure_draws_the_active_terminals(rng: np.random.Generator) -> None:
    structures = network_structure(_spec(), _genomes(rng))
    expected = {"s->X": 2, "X->Y": 7, "s->Y": 0}
    for agent in structures.values():
        fig = structure_figure(agent)
        ax = fig.axes[0]
        by_gid = {c.get_gid(): len(c.get_offsets()) for c in ax.collections}
        for link in agent.links:
            assert by_gid[f"active:{link.name}"] == expected[link.name] == link.n_active
            assert by_gid[f"inactive:{link.name}"] == len(link.active) - expected[link.name]
        assert by_gid["E"] == agent.e_grid[0] * agent.e_grid[1]
        assert by_gid["I"] == agent.i_grid[0] * agent.i_grid[1]
        circles = [p.get_gid() for p in ax.patches if (p.get_gid() or "").startswith("radius:")]
        assert circles == [f"radius:{s.name}" for s in agent.sets if s.radius > 0]
        radii = {p.get_gid(): p.get_radius() for p in ax.patches if p.get_gid() in circles}
        for s in agent.sets:
            if s.radius > 0:
                assert radii[f"radius:{s.name}"] == pytest.approx(s.radius)
    # an active terminal sits where its genes put it: 0.5 -> 0.5 on [-0.25, 1.25]
    sx = structures["X"].links[0]
    assert np.allclose(sx.terminals[0], [0.5, 0.5]) and sx.active.tolist() == [
        True, False, True, False]  # fmt: skip


def test_fitness_and_measures_figures() -> None:
    epochs = np.arange(4)
    stats = {
        name: {"": {"epoch": epochs, "best": epochs * k, "median": epochs * k / 2}}
        for k, name in enumerate(("top", "G", "A", "B", "C"), start=1)
    }
    fig = fitness_figure(stats, order=["top", "G", "A", "B", "C", "missing"])
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == ["top", "G", "A", "B", "C"]
    best, median = shown[1].lines[:2]
    assert np.array_equal(best.get_ydata(), epochs * 2)
    assert np.array_equal(median.get_ydata(), epochs * 1.0)
    m = {"ss": {"E_tr": {"epoch": epochs, "value": epochs / 4}, "progress": {
        "epoch": epochs, "value": epochs / 8}}}  # fmt: skip
    mf = measures_figure(m)
    assert [ln.get_label() for ln in mf.axes[0].lines] == ["E_tr", "progress"]
    with pytest.raises(ValueError):
        fitness_figure({})


def test_png_and_page_are_self_contained() -> None:
    fig = heatmap_figure({"left": np.arange(4.0)}, (2, 2))
    uri = png_data_uri(fig)
    assert uri.startswith("data:image/png;base64,iVBOR")
    text = page("t <x>", "<p>body</p>")
    assert "<title>t &lt;x&gt;</title>" in text and "http" not in text


def test_species_tree_figure_places_every_species() -> None:
    leaf = lambda name, origin="new": Node(name, "ps", 4, origin, ())  # noqa: E731
    g = Node(
        "G",
        "cg",
        1,
        "frozen (one) from s1",
        (leaf("A", "frozen (one) from s1"), leaf("d->A", "frozen (one) from s1")),
    )
    top = Node("top", "cg", 5, "new", (g, leaf("SC", "seeded from s1"), leaf("B")))
    pos = layout(top)
    assert pos == {"A": (0.0, 2), "d->A": (1.0, 2), "G": (0.5, 1), "SC": (2.0, 1),
                   "B": (3.0, 1), "top": (1.75, 0)}  # fmt: skip
    fig = species_tree_figure(top, {"G": 1, "SC": 3})
    boxes = {t.get_gid(): t for t in fig.axes[0].texts if (t.get_gid() or "").startswith("sp")}
    assert set(boxes) == {f"species:{n}" for n in pos}
    colour = lambda n: boxes[f"species:{n}"].get_bbox_patch().get_facecolor()  # noqa: E731
    assert colour("A") == colour("G") != colour("SC") != colour("B")
    assert sorted(t.get_text() for t in fig.axes[0].texts if not t.get_gid()) == ["1", "3"]


def test_the_per_trial_table_by_hand() -> None:
    from hcce.viz.criteria import trial_table

    header, rows = trial_table([[True, False], [True, True]], [1.0, 0.5])
    assert header == ["lifetime", "trial 1", "trial 2"]
    assert rows == [["0", "✓", "·"], ["1", "✓", "✓"], ["success", "100%", "50%"]]
    header, _ = trial_table([[True] * 12], [1.0] * 12)  # past six trials: numbers only
    assert header[1:3] == ["1", "2"] and header[-1] == "12"
