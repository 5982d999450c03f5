"""The ``local`` backend: the experiment's evaluator in this process, as without a backend."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hcce.brain.backend import resolve_backend
from hcce.brain.build_class import build_class
from hcce.experiments.evaluator import Evaluator
from hcce.experiments.spec import Experiment


class LocalBackend:
    """``evaluate(batch, key)`` by the in-process :class:`Evaluator` (no ``map``: the engine
    evaluates the chunks one after the other)."""

    name = "local"

    def __init__(self, experiment: Experiment, brain: str, lifetimes: int) -> None:
        self.brain = resolve_backend(brain)
        self.evaluator = Evaluator(experiment, self.brain, lifetimes=lifetimes)

    def __call__(self, batch: Mapping[str, np.ndarray], key) -> dict:
        return self.evaluator(batch, key)

    def describe(self) -> dict:
        return {"evaluation": self.name, "workers": 1, "build": build_class(self.brain)}

    def close(self) -> None:
        pass

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
