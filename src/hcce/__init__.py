"""hcce: Hierarchical Cooperative CoEvolution (HCCE) of brain-inspired cognitive systems.

Subpackages, and the only direction imports go (docs/model.md §1):
``coevo`` (generic engine), ``neural`` (agents, links, rules, network step),
``world`` (robot, T-maze, protocol), ``brain`` (closed loop, measures),
``experiments``, ``store``, ``parallel``, ``viz``, ``cli``.

Importing ``hcce`` itself imports no JAX, so the CLI can set XLA flags first (docs/model.md §10).
"""

__version__ = "0.1.0"
