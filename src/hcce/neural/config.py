"""Constants of the neural model (docs/model.md §3.3–§3.5), all in one frozen config.

The defaults are those of docs/model.md §3; a model file may override any of them. The
config is hashable, so it can sit in the static part of a jitted function's arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

from hcce.errors import HcceError


class NeuralConfigError(HcceError):
    """A neural setting ([neural] of a model) out of its range."""


READOUTS = ("push_pull", "mean")


@dataclass(frozen=True)
class NeuralConfig:
    """Decoding ranges of the agent genomes and the motor readout.

    ``eta`` is decoded on a log scale, ``eta = eta_max * 10**(-eta_decades * (1 - gene))``;
    every other range is linear.
    """

    radius_max: float = 0.6
    eta_max: float = 0.3
    eta_decades: float = 3.0
    gain_max: float = 4.0
    alpha_range: tuple[float, float] = (0.05, 1.0)
    beta_range: tuple[float, float] = (1.0, 10.0)
    theta_range: tuple[float, float] = (0.0, 1.0)
    terminal_range: tuple[float, float] = (-0.25, 1.25)
    v_max: float = 0.144  # m/s, the Khepera's top wheel speed (docs/model.md §4)
    readout: str = "push_pull"

    def __post_init__(self) -> None:
        if self.readout not in READOUTS:
            raise NeuralConfigError(
                f"unknown motor readout {self.readout!r}; choose one of {READOUTS}"
            )
        for name in ("alpha_range", "beta_range", "theta_range", "terminal_range"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise NeuralConfigError(
                    f"{name} must be (low, high) with low <= high, got {(lo, hi)}"
                )
        for name in ("radius_max", "eta_max", "gain_max", "v_max"):
            if not getattr(self, name) >= 0:
                raise NeuralConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
