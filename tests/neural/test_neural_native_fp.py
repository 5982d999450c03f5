"""Loading the native kernel must not change the process's float semantics (flush-to-zero)."""

from __future__ import annotations

import numpy as np

from hcce.neural.native import available


def test_subnormals_survive_loading_the_kernel() -> None:
    available()  # builds and loads the kernel if it can
    tiny = np.float32(np.finfo(np.float32).smallest_subnormal)
    assert tiny > 0
    assert np.float32(tiny * np.float32(1.0)) > 0  # with flush-to-zero on this would be 0
