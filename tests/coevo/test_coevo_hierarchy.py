"""Hierarchy declared as data: structure, inheritance of expressions, and clear bad-input errors."""

from __future__ import annotations

import numpy as np
import pytest

from hcce import coevo
from hcce.coevo import FitnessExpressionError, HierarchyError, SeedError


def _tree(**top_kw) -> list[coevo.SpeciesSpec]:
    return [
        coevo.ps("A", 4, 2),
        coevo.cg("G1", 3, ["A", "B"]),
        coevo.ps("B", 5, 3),
        coevo.cg("top", 6, ["G1", "C"], fitness={"t": "m"}, **top_kw),
        coevo.ps("C", 2, 1, fitness={"t": "m * 2"}),
    ]


def test_preorder_structure_and_inheritance() -> None:
    h = coevo.build_hierarchy(_tree())
    assert h.names == ("top", "G1", "A", "B", "C")
    assert h.parent.tolist() == [-1, 0, 1, 1, 0]
    assert h.parent_col.tolist() == [-1, 0, 0, 1, 1]
    assert h.members == ((1, 4), (2, 3), (), (), ())
    assert h.sizes.tolist() == [6, 3, 4, 5, 2]
    assert h.ps.tolist() == [2, 3, 4]
    assert h.subtree(1).tolist() == [1, 2, 3]
    assert h.subtree(0).tolist() == [0, 1, 2, 3, 4]
    # G1, A, B inherit the top's expression; C declares its own.
    texts = [prog[0][1].text for prog in h.fitness]
    assert texts == ["m", "m", "m", "m", "m * 2"]


def test_declaration_order_does_not_matter() -> None:
    a, b = coevo.build_hierarchy(_tree()), coevo.build_hierarchy(list(reversed(_tree())))
    assert a.names == b.names
    assert a.stream_ids.tolist() == b.stream_ids.tolist()


@pytest.mark.parametrize(
    ("specs", "match"),
    [
        (
            [coevo.cg("top", 2, ["X"], fitness={"t": "m"}), coevo.ps("A", 2, 1)],
            "unknown member species 'X'",
        ),
        (
            [
                coevo.cg("top", 2, ["G1", "G2"], fitness={"t": "m"}),
                coevo.cg("G1", 2, ["A"]),
                coevo.cg("G2", 2, ["A"]),
                coevo.ps("A", 2, 1),
            ],
            "species 'A' is a member of two CGs: 'G1' and 'G2'",
        ),
        (
            [
                coevo.cg("top", 2, ["A"], fitness={"t": "m"}),
                coevo.ps("A", 2, 1),
                coevo.cg("X", 2, ["Y"]),
                coevo.cg("Y", 2, ["X"]),
            ],
            "cycle in the hierarchy: X -> Y -> X|cycle in the hierarchy: Y -> X -> Y",
        ),
        (
            [coevo.cg("top", 2, ["top"], fitness={"t": "m"})],
            "cycle in the hierarchy: top -> top",
        ),
        (
            [
                coevo.cg("top", 2, ["A"], fitness={"t": "m"}),
                coevo.cg("other", 2, ["B"], fitness={"t": "m"}),
                coevo.ps("A", 2, 1),
                coevo.ps("B", 2, 1),
            ],
            "two top CGs: 'top' and 'other'",
        ),
        (
            [
                coevo.cg("top", 2, ["A"], fitness={"t": "m"}),
                coevo.ps("A", 2, 1),
                coevo.ps("Z", 2, 1),
            ],
            "PS species 'Z' is not a member of any CG",
        ),
        (
            [
                coevo.cg("top", 2, ["A"], fitness={"t": "m"}),
                coevo.ps("A", 2, 1),
                coevo.ps("A", 2, 1),
            ],
            "species 'A' is declared twice",
        ),
        (
            [coevo.cg("top", 2, ["A"]), coevo.ps("A", 2, 1)],
            "top CG 'top' declares no fitness",
        ),
    ],
)
def test_bad_structure_names_the_culprit(specs: list, match: str) -> None:
    with pytest.raises(HierarchyError if "fitness" not in match else FitnessExpressionError) as err:
        coevo.build_hierarchy(specs)
    assert "\n" not in str(err.value)
    assert any(m in str(err.value) for m in match.split("|")), str(err.value)


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: coevo.ps("A", 0, 2), HierarchyError, "species 'A': population size must be >= 1"),
        (
            lambda: coevo.ps("A", None, 2),
            HierarchyError,
            "species 'A': population size is required",
        ),
        (lambda: coevo.ps("A", 3, 0), HierarchyError, "genome_length must be an int >= 1"),
        (lambda: coevo.cg("G", 3, []), HierarchyError, "CG species 'G' has no members"),
        (lambda: coevo.cg("G", 3, "AB"), HierarchyError, "members must be a sequence of names"),
        (lambda: coevo.cg("G", 3, ["A", "A"]), HierarchyError, "lists member 'A' twice"),
        (lambda: coevo.ps("A", 3, 2, frozen="one"), SeedError, "frozen species 'A' has no source"),
        (lambda: coevo.ps("A", 3, 2, frozen="all"), HierarchyError, "frozen must be None"),
        (
            lambda: coevo.ps("A", 3, 2, seed_population=np.zeros((3, 4))),
            SeedError,
            "seed genome length 4 does not match genome_length 2",
        ),
        (
            lambda: coevo.ps("A", 3, 2, seed_population=np.zeros((5, 2))),
            SeedError,
            "seed population has 5 rows, expected 3",
        ),
        (
            lambda: coevo.ps("A", 3, 2, seed_population=np.full((3, 2), 1.5)),
            SeedError,
            "seed genomes must lie in [0, 1]",
        ),
        (
            lambda: coevo.cg("G", 3, ["A", "B"], seed_population=np.zeros((3, 3), dtype=int)),
            SeedError,
            "seed has 3 genes per individual, its seed_members name 2",
        ),
        (
            lambda: coevo.ps("A", 3, 2, operators=coevo.Operators(replace_fraction=1.5)),
            HierarchyError,
            "replace_fraction must be in [0, 1]",
        ),
        (
            lambda: coevo.ps(
                "A", 3, 2, frozen="one", seed_population=np.zeros((2, 2)), seed_champion=2
            ),
            SeedError,
            "seed_champion 2 outside its 2-row source",
        ),
    ],
)
def test_bad_species_names_the_culprit(make, error, match: str) -> None:
    with pytest.raises(error, match=None) as err:
        make()
    assert match in str(err.value)
    assert isinstance(err.value, ValueError)


def test_bad_config() -> None:
    with pytest.raises(HierarchyError, match="coverage must be"):
        coevo.EngineConfig(coverage="all")  # type: ignore[arg-type]
    with pytest.raises(HierarchyError, match="chunk_size must be >= 1"):
        coevo.EngineConfig(chunk_size=0)


def test_declared_measures_are_checked_at_build_time() -> None:
    cfg = coevo.EngineConfig(measures={"t": ("m",)})
    coevo.make_engine(_tree(), cfg)
    bad = _tree()
    bad[4] = coevo.ps("C", 2, 1, fitness={"t": "m * E_wm"})
    with pytest.raises(
        FitnessExpressionError, match=r"species 'C', task 't'.*unknown measure 'E_wm'"
    ):
        coevo.make_engine(bad, cfg)
    bad[4] = coevo.ps("C", 2, 1, fitness={"t2": "m"})
    with pytest.raises(
        FitnessExpressionError, match="species 'C': fitness names unknown task 't2'"
    ):
        coevo.make_engine(bad, cfg)


def test_secondary_components_must_agree_across_tasks() -> None:
    specs = _tree(secondary={"t": ["m", "m * m"], "u": "m"})
    with pytest.raises(FitnessExpressionError, match="same number"):
        coevo.build_hierarchy(specs)
    h = coevo.build_hierarchy(_tree(secondary={"t": ["m", "max(m, 1e-3)"]}))
    assert [len(c) for c in h.secondary] == [2, 2, 2, 2, 2]  # inherited down the tree
