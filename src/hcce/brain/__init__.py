"""The composite model: closed loop of brain and world, and the measures (DESIGN §5)."""
