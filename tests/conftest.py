"""Test-suite set-up: two XLA host devices, a persistent compile cache, fixed Hypothesis seeds."""

from __future__ import annotations

import os
from pathlib import Path

from hcce.xla_setup import configure_compilation_cache, configure_host_devices

configure_host_devices(2)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

configure_compilation_cache(str(Path(__file__).resolve().parent.parent / ".jax_cache"))

# Fixed seeds: Hypothesis derandomised, so a run is reproducible and CI cannot flake.
settings.register_profile(
    "hcce",
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("hcce")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
