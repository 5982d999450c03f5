"""The T-maze arena as data (docs/model.md §4), built from :class:`~hcce.world.config.MazeConfig`.

Everything the simulator needs about the arena is an array: wall segments, end-zone
rectangles, reward-source points, lamp points. A longer stem or a wider corridor is a config
change only. This module is NumPy-only (no JAX), so plots and the renderer can use it too.

Side indices everywhere in :mod:`hcce.world`: ``LEFT = 0`` (x < 0), ``RIGHT = 1`` (x > 0).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from hcce.world.config import MazeConfig

LEFT = 0
RIGHT = 1


class MazeGeometry(NamedTuple):
    """Arrays describing one maze (float32, metres)."""

    walls: np.ndarray  # (S, 2, 2): segment s runs from walls[s, 0] to walls[s, 1]
    end_zones: np.ndarray  # (2, 4): [x_min, y_min, x_max, y_max] per side (LEFT, RIGHT)
    reward_sources: np.ndarray  # (2, 2): the reward source point per side
    lamps: np.ndarray  # (2, 2): the cue lamp point per side
    cross_y: float  # y where the stem ends and the cross-corridor begins
    junction: np.ndarray  # (2,): centre of the stem/cross-corridor junction
    zone_x: float  # |x| beyond which a centre in the cross-corridor is in an end zone
    bounds: np.ndarray  # (4,): [x_min, y_min, x_max, y_max] of the whole arena


@functools.lru_cache(maxsize=64)
def build_maze(config: MazeConfig) -> MazeGeometry:
    """The walls, zones, sources and lamps of the T-maze described by ``config``."""
    half = config.stem_width / 2
    top = config.stem_length  # the stem ends where the cross-corridor begins
    far = config.stem_length + config.arm_width  # the cross-corridor's far wall
    reach = config.arm_reach
    walls = np.array(
        [
            [(-half, 0.0), (half, 0.0)],  # stem bottom
            [(-half, 0.0), (-half, top)],  # stem left wall
            [(half, 0.0), (half, top)],  # stem right wall
            [(-reach, top), (-half, top)],  # left arm, near wall
            [(half, top), (reach, top)],  # right arm, near wall
            [(-reach, top), (-reach, far)],  # left arm, end wall
            [(reach, top), (reach, far)],  # right arm, end wall
            [(-reach, far), (reach, far)],  # far wall of the cross-corridor
        ],
        dtype=np.float32,
    )
    zone_x = reach - config.end_zone_length
    end_zones = np.array([[-reach, top, -zone_x, far], [zone_x, top, reach, far]], np.float32)
    centre_x = reach - config.end_zone_length / 2
    # On the far wall above the end-zone centre: off the arm's axis (docs/model.md §4).
    reward_sources = np.array([[-centre_x, far], [centre_x, far]], np.float32)
    lamps = np.array([[-half, config.lamp_height], [half, config.lamp_height]], np.float32)
    return MazeGeometry(
        walls=walls,
        end_zones=end_zones,
        reward_sources=reward_sources,
        lamps=lamps,
        cross_y=float(top),
        junction=np.array([0.0, top + config.arm_width / 2], np.float32),
        zone_x=float(zone_x),
        bounds=np.array([-reach, 0.0, reach, far], np.float32),
    )


def point_segment_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """NumPy distance from each point (..., 2) to each segment (S, 2, 2): shape (..., S)."""
    a, b = walls[:, 0], walls[:, 1]
    ab = b - a
    ap = points[..., None, :] - a
    s = np.clip(np.sum(ap * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    closest = a + s[..., None] * ab
    return np.linalg.norm(points[..., None, :] - closest, axis=-1)
