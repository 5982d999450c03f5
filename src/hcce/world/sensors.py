"""The robot's 24 sensors (DESIGN §4): 8 distance, 8 light, 8 reward, in JAX.

Sensor ``i`` (of each kind) sits on the body surface at angle ``SENSOR_ANGLES[i] = i·45°``
counter-clockwise from the heading: 0 front, 1 front-left, 2 left, 3 back-left, 4 back,
5 back-right, 6 right, 7 front-right. A mirror image (x -> −x) maps sensor ``i`` onto sensor
``(8 − i) % 8``.

- distance: a ray from the sensor along its direction; ``clip(1 − d/range, 0, 1)`` with d the
  distance to the nearest wall hit (0 when nothing is hit within range). All 8 rays are cast
  against all wall segments at once (one broadcast, no loop).
- light: ``max(0, cos φ) / (1 + (d/d0)^2)``, clipped to [0, 1], with d and φ the distance and
  angle from the sensor (position and direction) to the source. Walls do not occlude light: the
  lamps sit on the stem walls, the reward sources on the far wall, both facing the inside.
- reward: the same law from the active reward source, only while the robot is in the rewarded
  area (the caller decides ``active``).

Functions work on one robot; ``vmap`` them for a batch.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

N_SENSORS = 8
SENSOR_ANGLES = np.arange(N_SENSORS, dtype=np.float32) * np.float32(np.pi / 4)
MIRROR = (N_SENSORS - np.arange(N_SENSORS)) % N_SENSORS  # sensor i <-> sensor MIRROR[i]


def sensor_frames(
    pos: jnp.ndarray, heading: jnp.ndarray, radius: float
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Positions (8, 2) on the body surface and unit directions (8, 2) of the sensors."""
    angles = heading + SENSOR_ANGLES
    dirs = jnp.stack([jnp.cos(angles), jnp.sin(angles)], -1)
    return pos + radius * dirs, dirs


def _cross(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def ray_distances(origins: jnp.ndarray, dirs: jnp.ndarray, walls: jnp.ndarray) -> jnp.ndarray:
    """Distance along each ray (R, 2)+(R, 2) to its first wall (S, 2, 2) hit; inf if none."""
    p = walls[None, :, 0]  # (1, S, 2)
    e = walls[None, :, 1] - walls[None, :, 0]
    u = dirs[:, None]  # (R, 1, 2)
    w = p - origins[:, None]  # (R, S, 2)
    denom = _cross(u, e)
    parallel = jnp.abs(denom) < 1e-12
    safe = jnp.where(parallel, 1.0, denom)
    t = _cross(w, e) / safe  # distance along the ray (u is a unit vector)
    s = _cross(w, u) / safe  # position along the segment, in [0, 1] when hit
    # The sensor is on the body surface, which may touch a wall: accept t a hair below 0.
    hit = ~parallel & (t >= -1e-6) & (s >= 0.0) & (s <= 1.0)
    return jnp.min(jnp.where(hit, jnp.maximum(t, 0.0), jnp.inf), axis=1)


def distance_readings(
    pos: jnp.ndarray, heading: jnp.ndarray, walls: jnp.ndarray, radius: float, sensing_range: float
) -> jnp.ndarray:
    """The 8 distance readings ``clip(1 − d/range, 0, 1)`` (no noise)."""
    origins, dirs = sensor_frames(pos, heading, radius)
    d = ray_distances(origins, dirs, walls)
    return jnp.clip(1.0 - d / sensing_range, 0.0, 1.0)


def light_law(
    origins: jnp.ndarray, dirs: jnp.ndarray, source: jnp.ndarray, d0: float
) -> jnp.ndarray:
    """``max(0, cos φ) / (1 + (d/d0)^2)`` clipped to [0, 1], per sensor (no noise)."""
    vec = source - origins
    d = jnp.sqrt(jnp.sum(vec * vec, -1))
    cos_phi = jnp.sum(dirs * vec, -1) / jnp.maximum(d, 1e-9)
    return jnp.clip(jnp.maximum(cos_phi, 0.0) / (1.0 + (d / d0) ** 2), 0.0, 1.0)


def source_readings(
    pos: jnp.ndarray,
    heading: jnp.ndarray,
    source: jnp.ndarray,
    active: jnp.ndarray,
    radius: float,
    d0: float,
) -> jnp.ndarray:
    """Light (or reward) readings from ``source``; all 0 unless ``active`` (no noise)."""
    origins, dirs = sensor_frames(pos, heading, radius)
    return jnp.where(active, light_law(origins, dirs, source, d0), 0.0)
