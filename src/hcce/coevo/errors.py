"""The engine's errors: one ValueError subclass per kind of bad input, each raised with a
one-line message that names the offending item (species, member, task, measure, gene)."""

from __future__ import annotations

from hcce.errors import HcceError


class CoevoError(HcceError):
    """Base class of every bad-input error of :mod:`hcce.coevo`."""


class HierarchyError(CoevoError):
    """The species hierarchy is malformed (unknown member, cycle, two top CGs, bad size...)."""


class FitnessExpressionError(CoevoError):
    """A fitness or secondary expression does not parse, or names something unknown."""


class SeedError(CoevoError):
    """A seeded or frozen species' source population does not fit its species."""


class CheckpointError(CoevoError):
    """A checkpoint does not match the engine, or holds impossible values."""


class EvaluationError(CoevoError):
    """The evaluator returned measures of the wrong shape, missing names or non-finite values."""
