"""The composite model: closed loop of brain and world, and the measures (docs/model.md §5)."""
