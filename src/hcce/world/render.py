"""A small NumPy rasteriser of the T-maze and the robot, for the Gymnasium ``rgb_array`` mode.

No matplotlib: the ``gym`` extra stays light and a frame costs about a millisecond. Colours:
walls black, floor white, end zones pale (the rewarded one green once known), lamp yellow
while on, reward sources green dots, robot blue with a red heading mark. Figures for papers
are drawn by :func:`hcce.viz.maze.plot_paths` instead.
"""

from __future__ import annotations

import numpy as np

from hcce.world.config import WorldConfig
from hcce.world.maze import build_maze, point_segment_distance

FLOOR = (255, 255, 255)
OUTSIDE = (200, 200, 200)
WALL = (0, 0, 0)
ZONE = (225, 225, 240)
REWARD_ZONE = (170, 230, 170)
LAMP = (255, 200, 0)
SOURCE = (0, 140, 0)
ROBOT = (40, 90, 220)
HEADING = (220, 30, 30)


def render_frame(
    config: WorldConfig,
    pos: np.ndarray,
    heading: float,
    cue_side: int | None = None,
    lamp_on: bool = False,
    rewarded_sides: tuple[int, ...] = (),
    px_per_m: float = 400.0,
    margin_m: float = 0.02,
) -> np.ndarray:
    """An (H, W, 3) uint8 image of the maze with the robot at ``pos``/``heading``."""
    geo = build_maze(config.maze)
    maze = config.maze
    x0, y0, x1, y1 = (float(v) for v in geo.bounds)
    x0, y0, x1, y1 = x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m
    w, h = round((x1 - x0) * px_per_m), round((y1 - y0) * px_per_m)
    xs = x0 + (np.arange(w) + 0.5) / px_per_m
    ys = y1 - (np.arange(h) + 0.5) / px_per_m  # image rows go down, y goes up
    px, py = np.meshgrid(xs, ys)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = OUTSIDE

    def paint(mask: np.ndarray, colour: tuple[int, int, int]) -> None:
        img[mask] = colour

    half, top = maze.stem_width / 2, geo.cross_y
    paint((np.abs(px) <= half) & (py >= 0) & (py <= top), FLOOR)
    paint((np.abs(px) <= maze.arm_reach) & (py >= top) & (py <= float(geo.bounds[3])), FLOOR)
    for side, (zx0, zy0, zx1, zy1) in enumerate(geo.end_zones):
        colour = REWARD_ZONE if side in rewarded_sides else ZONE
        paint((px >= zx0) & (px <= zx1) & (py >= zy0) & (py <= zy1), colour)
    points = np.stack([px, py], -1)
    paint(point_segment_distance(points, geo.walls).min(-1) <= 1.5 / px_per_m, WALL)
    for src in geo.reward_sources:
        paint(np.hypot(px - src[0], py - src[1]) <= 0.008, SOURCE)
    if cue_side is not None and lamp_on:
        lamp = geo.lamps[int(cue_side)]
        paint(np.hypot(px - lamp[0], py - lamp[1]) <= 0.012, LAMP)
    r = config.robot.radius
    paint(np.hypot(px - pos[0], py - pos[1]) <= r, ROBOT)
    # Heading mark: the points of the body within 3 mm of the ray from the centre.
    u = np.array([np.cos(heading), np.sin(heading)])
    rel = np.stack([px - pos[0], py - pos[1]], -1)
    along = rel @ u
    across = np.abs(rel @ np.array([-u[1], u[0]]))
    paint((along >= 0) & (along <= r) & (across <= 0.003), HEADING)
    return img
