"""The 10 plasticity rules (docs/model.md §3.2): the coefficient form equals each rule's own
function and the reference table, and the rules keep w in [0, 1] by themselves (all but Oja)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hcce.neural import reference
from hcce.neural.rules import (
    RULE_COEFFICIENTS,
    RULE_NAMES,
    RULE_SELECTORS,
    RULES,
    dw_by_rule,
    dw_from_coefficients,
)

GRID = np.linspace(0.0, 1.0, 11)
X, Y, W = (a.ravel() for a in np.meshgrid(GRID, GRID, GRID, indexing="ij"))


@pytest.mark.parametrize("rule", range(10))
def test_coefficient_form_equals_rule_and_reference(rule: int) -> None:
    with jax.enable_x64(True):
        x, y, w = (jnp.asarray(v, jnp.float64) for v in (X, Y, W))
        direct = np.asarray(dw_by_rule(rule, x, y, w))
        coef = jnp.asarray(RULE_COEFFICIENTS[rule])
        sel = jnp.asarray(RULE_SELECTORS[rule])
        batched = np.asarray(dw_from_coefficients(coef, sel, x, y, w))
    table = np.array([reference.rule_dw(rule, *v) for v in zip(X, Y, W, strict=True)])
    np.testing.assert_allclose(direct, table, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(batched, table, rtol=1e-12, atol=1e-14)


def test_pool_is_ten_distinct_rules() -> None:
    assert len(RULES) == len(RULE_NAMES) == 10
    values = np.stack([reference.rule_dw(r, 0.7, 0.2, 0.4) for r in range(1, 10)])
    assert len(np.unique(np.round(values, 12))) == 9


def test_hand_computed_values() -> None:
    # x=0.8, y=0.5, w=0.25
    assert reference.rule_dw(1, 0.8, 0.5, 0.25) == pytest.approx(0.75 * 0.4)
    assert reference.rule_dw(2, 0.8, 0.5, 0.25) == pytest.approx(0.5 * (0.8 - 0.25))  # y(x-w)
    assert reference.rule_dw(3, 0.8, 0.5, 0.25) == pytest.approx(0.8 * (0.5 - 0.25))  # x(y-w)
    assert reference.rule_dw(7, 0.8, 0.5, 0.25) == 0.0  # G = xy(2y-1) = 0 at y = 1/2
    assert reference.rule_dw(9, 0.8, 0.2, 0.25) == pytest.approx(0.25 * (0.6 * -0.6))
    assert reference.rule_dw(4, 0.5, 0.5, 0.25) == pytest.approx(0.75 * np.tanh(2.0))


unit = st.floats(0.0, 1.0, allow_nan=False)


@given(x=unit, y=unit, w=unit, eta=st.floats(0.0, 1.0))
def test_rules_keep_weights_in_range_without_clip(x, y, w, eta) -> None:
    for rule in range(10):
        if RULE_NAMES[rule] == "Oja":
            continue
        new = w + eta * reference.rule_dw(rule, x, y, w)
        assert -1e-12 <= new <= 1 + 1e-12, (RULE_NAMES[rule], x, y, w, eta, new)


def test_oja_needs_the_clip() -> None:
    # w (1 - y^2) + x y at w = x = 1, y = 1/2 is 1.25: Oja alone leaves [0, 1].
    assert 1.0 + 1.0 * reference.rule_dw(8, 1.0, 0.5, 1.0) == pytest.approx(1.25)
