"""Cortical plane geometry (docs/model.md §3.1): neuron grids and circular synaptic neighbourhoods.

Neurons sit at cell centres of a (columns, rows) grid on the unit square; index ``row *
columns + column``. Target ``n`` receives from source ``j`` of a set with radius ``r`` iff
``r > 0`` and ``|p_n - p_j| <= r``; a radius-0 set has no synapses, and a neuron never
synapses onto itself. Computed in float64 so every path makes the same discrete choices.
"""

from __future__ import annotations

import numpy as np


def grid_positions(grid: tuple[int, int]) -> np.ndarray:
    """Cell-centre positions ``[columns * rows, 2]`` of a grid on the unit square."""
    cols, rows = grid
    xs = (np.arange(cols, dtype=np.float64) + 0.5) / cols
    ys = (np.arange(rows, dtype=np.float64) + 0.5) / rows
    gx, gy = np.meshgrid(xs, ys)  # row-major: index = row * cols + col
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def pairwise_distances(targets: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Euclidean distances ``[..., n_targets, n_sources]`` (leading axes broadcast)."""
    diff = targets[..., :, None, :] - sources[..., None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def neighbourhood_mask(
    distances: np.ndarray,
    radius: np.ndarray,
    *,
    exclude_self: bool = False,
    source_active: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean synapse mask ``[..., n, m]`` for radii ``[...]``.

    ``exclude_self`` removes the diagonal (a set whose source and target are the same
    population); ``source_active [..., m]`` removes inactive sources (terminals off the plane).
    """
    r = np.asarray(radius, dtype=np.float64)[..., None, None]
    mask = (r > 0) & (distances <= r)
    if exclude_self:
        n, m = distances.shape[-2:]
        mask = mask & ~np.eye(n, m, dtype=bool)
    if source_active is not None:
        mask = mask & np.asarray(source_active, dtype=bool)[..., None, :]
    return mask
