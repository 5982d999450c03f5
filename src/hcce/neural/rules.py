"""The pool of 10 Hebbian-like plasticity rules (docs/model.md §3.2).

``x`` is the presynaptic activation at t, ``y`` the postsynaptic activation at t+1, ``w`` the
weight; the update is ``w <- clip(w + eta * dw, 0, 1)``. Each rule is a pure function below.

The batched path does not branch on the rule: every rule is a polynomial in (x, y, w),
``c0 xy + c1 wxy + c2 wy + c3 wx + c4 y^2 w``, plus a soft-bounded term
``(1 - w) F+ + w F- = F+ - w |F|`` of one of three functions F (tanh covariance, BCM-like G,
signed covariance c). A synapse set carries five coefficients and a three-way one-hot selector
(``RULE_COEFFICIENTS``, ``RULE_SELECTORS``), and :func:`dw_from_coefficients` evaluates it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

RULE_NAMES = (
    "fixed",
    "plain Hebb",
    "postsynaptic",
    "presynaptic",
    "covariance",
    "anti-Hebb",
    "pre-gated depression",
    "BCM-like",
    "Oja",
    "signed covariance",
)


def _soft_bounded(f, w):
    """(1 - w) F if F > 0 else w F: pushes towards 1 on potentiation, towards 0 on depression."""
    return jnp.where(f > 0, (1 - w) * f, w * f)


def covariance_f(x, y):
    return jnp.tanh(4 * (1 - jnp.abs(x - y)) - 2)


def bcm_g(x, y):
    return x * y * (2 * y - 1)


def signed_covariance_c(x, y):
    return (2 * x - 1) * (2 * y - 1)


def fixed(x, y, w):
    return jnp.zeros_like(w * x * y)


def plain_hebb(x, y, w):
    return (1 - w) * x * y


def postsynaptic(x, y, w):
    return w * (x - 1) * y + (1 - w) * x * y


def presynaptic(x, y, w):
    return w * x * (y - 1) + (1 - w) * x * y


def covariance(x, y, w):
    return _soft_bounded(covariance_f(x, y), w)


def anti_hebb(x, y, w):
    return -w * x * y


def pre_gated_depression(x, y, w):
    return -w * x * (1 - y)


def bcm_like(x, y, w):
    return _soft_bounded(bcm_g(x, y), w)


def oja(x, y, w):
    return y * (x - y * w)


def signed_covariance(x, y, w):
    return _soft_bounded(signed_covariance_c(x, y), w)


RULES = (
    fixed,
    plain_hebb,
    postsynaptic,
    presynaptic,
    covariance,
    anti_hebb,
    pre_gated_depression,
    bcm_like,
    oja,
    signed_covariance,
)

# Coefficients of the monomials (xy, wxy, wy, wx, y^2 w), one row per rule.
RULE_COEFFICIENTS = np.array(
    [
        [0, 0, 0, 0, 0],  # fixed
        [1, -1, 0, 0, 0],  # (1-w)xy
        [1, 0, -1, 0, 0],  # w(x-1)y + (1-w)xy = xy - wy
        [1, 0, 0, -1, 0],  # wx(y-1) + (1-w)xy = xy - wx
        [0, 0, 0, 0, 0],  # covariance: soft-bounded tanh term only
        [0, -1, 0, 0, 0],  # -wxy
        [0, 1, 0, -1, 0],  # -wx(1-y) = -wx + wxy
        [0, 0, 0, 0, 0],  # BCM-like: soft-bounded G term only
        [1, 0, 0, 0, -1],  # y(x - yw) = xy - y^2 w
        [0, 0, 0, 0, 0],  # signed covariance: soft-bounded c term only
    ],
    dtype=np.float64,
)
# One-hot selector of the soft-bounded term (tanh covariance, G, c), one row per rule.
RULE_SELECTORS = np.zeros((10, 3), dtype=np.float64)
RULE_SELECTORS[4, 0] = RULE_SELECTORS[7, 1] = RULE_SELECTORS[9, 2] = 1.0


def dw_from_coefficients(coef, sel, x, y, w):
    """Weight change of any rule from its coefficients ``coef [5]`` and selector ``sel [3]``.

    Written as ``A + w B`` so a fused kernel can read each weight once; the selected F is
    summed first (only one selector is 1), so the soft bound is applied once.
    """
    xy = x * y
    f = sel[0] * covariance_f(x, y) + sel[1] * bcm_g(x, y) + sel[2] * signed_covariance_c(x, y)
    a = coef[0] * xy + jnp.maximum(f, 0)
    b = coef[1] * xy + coef[2] * y + coef[3] * x + coef[4] * y * y - jnp.abs(f)
    return a + w * b


def dw_by_rule(rule: int, x, y, w):
    """The rule's own function (the oracle for :func:`dw_from_coefficients`)."""
    return RULES[rule](x, y, w)
