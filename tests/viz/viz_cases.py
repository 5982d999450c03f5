"""A tiny two-stage run (small model, two trials of short pairs) for the report tests."""

from __future__ import annotations

from experiment_cases import stage_texts, write

STAGE_1, STAGE_2 = stage_texts("v", trials=2, pattern_measures=True)
SPECIES_2 = ("top", "G", "A", "distance->A", "light->A", "H", "B", "reward->B", "B->SC", "SC",
             "A->SC")  # fmt: skip

__all__ = ["SPECIES_2", "STAGE_1", "STAGE_2", "write"]
