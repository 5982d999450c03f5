"""The safe fitness-expression language: what it computes and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from hcce.coevo import FitnessExpressionError, compile_expression, register_fitness

M = {"E_tr": np.array([0.0, 0.25, 1.0]), "E_wm": np.array([0.5, 0.0, 0.04])}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("E_tr", M["E_tr"]),
        ("E_tr * sqrt(E_wm)", M["E_tr"] * np.sqrt(M["E_wm"])),
        (
            "max(E_tr, 1e-3) * max(E_wm, 1e-3)",
            np.maximum(M["E_tr"], 1e-3) * np.maximum(M["E_wm"], 1e-3),
        ),
        ("-E_tr + 2 ** 2 - 1 / 4", -M["E_tr"] + 4 - 0.25),
        ("min(E_tr, E_wm, 0.1)", np.minimum(np.minimum(M["E_tr"], M["E_wm"]), 0.1)),
        ("abs(E_tr - 1) + floor(E_wm * 10)", np.abs(M["E_tr"] - 1) + np.floor(M["E_wm"] * 10)),
        ("clip(E_tr * 3, 0, 1)", np.clip(M["E_tr"] * 3, 0, 1)),
        ("exp(log(E_wm + 1))", M["E_wm"] + 1),
        ("0.5", np.full(3, 0.5)),
        ("(E_tr)", M["E_tr"]),
    ],
)
def test_values(text: str, expected: np.ndarray) -> None:
    expr = compile_expression(text)
    np.testing.assert_allclose(expr(M, 3), expected, rtol=1e-12)


def test_names_are_collected() -> None:
    assert compile_expression("E_tr * sqrt(E_wm)").names == {"E_tr", "E_wm"}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("E_tr *", "syntax error"),
        ("__import__('os')", "unknown function '__import__'"),
        ("np.sqrt(E_tr)", "unknown function 'np.sqrt'"),
        ("E_tr.real", "Attribute 'E_tr.real' is not allowed"),
        ("M['E_tr']", "is not allowed"),
        ("lambda: 1", "is not allowed"),
        ("E_tr if E_wm else 0", "is not allowed"),
        ("E_tr < 1", "is not allowed"),
        ("E_tr // 2", "is not allowed"),
        ("'text'", "constant 'text'"),
        ("True", "constant True"),
        ("sqrt(E_tr, E_wm)", "sqrt() takes 1 arguments, got 2"),
        ("max(E_tr)", "max() takes 2 or more arguments, got 1"),
        ("max(E_tr, x=1)", "positional arguments only"),
        ("foo(E_tr)", "unknown function 'foo'"),
        ("sqrt * 2", "function 'sqrt' used as a measure"),
        ("@nobody", "unregistered function 'nobody'"),
        (3, "is not a string"),
    ],
)
def test_refused(text, match: str) -> None:
    with pytest.raises(FitnessExpressionError) as err:
        compile_expression(text)
    assert match in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_measure_at_build_and_at_run_time() -> None:
    with pytest.raises(FitnessExpressionError, match="unknown measure 'E_c'"):
        compile_expression("E_tr * E_c", measures=frozenset(M))
    expr = compile_expression("E_tr * E_c")
    with pytest.raises(FitnessExpressionError, match="unknown measure 'E_c'"):
        expr(M, 3)


def test_registered_callables() -> None:
    register_fitness("coevo_test_double", lambda m: 2 * m["E_tr"])
    np.testing.assert_array_equal(compile_expression("@coevo_test_double")(M, 3), 2 * M["E_tr"])
    local = {"half": lambda m: m["E_wm"] / 2}
    np.testing.assert_array_equal(compile_expression("@half", local)(M, 3), M["E_wm"] / 2)
    with pytest.raises(FitnessExpressionError, match="not an identifier"):
        register_fitness("not a name", lambda m: m)


def test_wrong_result_shape() -> None:
    with pytest.raises(FitnessExpressionError, match="gave shape"):
        compile_expression("@bad", {"bad": lambda m: np.zeros(5)})(M, 3)
