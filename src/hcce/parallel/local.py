"""The ``local`` backend: the experiment's evaluator in this process, as without a backend."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from hcce.brain.build_class import build_class


class LocalBackend:
    """``evaluate(batch, key)`` by the evaluator ``factory`` builds, in this process; its
    ``map`` is the evaluator's (the chunks one after the other, several a call where the
    brain's numbers do not depend on the call's shape)."""

    name = "local"

    def __init__(self, factory: Callable, experiment: Any, brain: str, lifetimes: int) -> None:
        self.evaluator = factory(experiment, brain, lifetimes)
        self.brain = self.evaluator.backend
        self.chunk_size = self.evaluator.chunk_size()  # this process's device decides

    def __call__(self, batch: Mapping[str, np.ndarray], key) -> dict:
        return self.evaluator(batch, key)

    def map(self, chunks: Sequence[Mapping[str, np.ndarray]], key) -> list[dict]:
        return self.evaluator.map(chunks, key)

    def describe(self) -> dict:
        return {
            "evaluation": self.name,
            "workers": 1,
            "chunk_size": self.chunk_size,
            "build": build_class(self.brain),
        }

    def close(self) -> None:
        pass

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
