"""Robot body (docs/model.md §4): exact differential-drive kinematics and wall collision, in JAX.

Kinematics: with wheel speeds ``v_l, v_r`` held for ``dt``, the body moves along an arc of
speed ``v = (v_l + v_r)/2`` and turn rate ``ω = (v_r − v_l)/wheel_base``. The exact endpoint
is the arc's chord: length ``v·dt·sinc(ω·dt/2)`` in the direction ``θ + ω·dt/2`` (the usual
``x + v/ω (sin θ' − sin θ)`` form, written so that ``ω → 0`` needs no branch).

Collision: the circular body may not overlap any wall segment. A move whose endpoint would
overlap keeps its rotation, reverts its translation and counts as one bump. A disk's
overlap does not depend on its heading, so turning on the spot can never bump.

All functions work on one robot; ``vmap`` them for a batch.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from hcce.world.config import RobotConfig


def clean_action(action: jnp.ndarray, robot: RobotConfig) -> jnp.ndarray:
    """Wheel speeds (m/s) made safe: NaN -> 0 (a stalled motor), then clipped to ±v_max."""
    action = jnp.asarray(action, jnp.float32)
    return jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -robot.v_max, robot.v_max)


def arc_move(
    pos: jnp.ndarray, heading: jnp.ndarray, action: jnp.ndarray, robot: RobotConfig
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Exact arc kinematics, no walls: (new position (2,), new heading) after one step."""
    v_l, v_r = action[0], action[1]
    v = 0.5 * (v_l + v_r)
    turn = (v_r - v_l) / robot.wheel_base * robot.dt  # ω·dt
    # jnp.sinc(x) = sin(πx)/(πx); chord of an arc of angle Δ and length L is L·sin(Δ/2)/(Δ/2).
    chord = v * robot.dt * jnp.sinc(turn / (2 * jnp.pi))
    mid = heading + 0.5 * turn
    new_pos = pos + chord * jnp.stack([jnp.cos(mid), jnp.sin(mid)])
    return new_pos, wrap_angle(heading + turn)


def wrap_angle(angle: jnp.ndarray) -> jnp.ndarray:
    """Angle wrapped to [-π, π)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def wall_distances_sq(pos: jnp.ndarray, walls: np.ndarray) -> jnp.ndarray:
    """Squared distance from the point ``pos`` (2,) to each wall segment (S, 2, 2): (S,).

    x and y are kept apart (no trailing axis of 2) so XLA:CPU vectorises it under ``vmap``.
    """
    walls = np.asarray(walls, np.float32)
    ax, ay = walls[:, 0, 0], walls[:, 0, 1]
    ex, ey = walls[:, 1, 0] - ax, walls[:, 1, 1] - ay
    inv_len2 = (1.0 / (ex * ex + ey * ey)).astype(np.float32)
    px, py = pos[0] - ax, pos[1] - ay
    s = jnp.clip((px * ex + py * ey) * inv_len2, 0.0, 1.0)
    dx, dy = px - s * ex, py - s * ey
    return dx * dx + dy * dy


def min_wall_distance_sq(pos: jnp.ndarray, walls: np.ndarray) -> jnp.ndarray:
    """Squared distance from ``pos`` (2,) to the nearest wall: :func:`wall_distances_sq`'s min.

    The walls are static, so the loop unrolls at trace time into one fused kernel with each
    wall's numbers as constants (much faster under ``vmap`` on XLA:CPU than the broadcast).
    """
    best = jnp.asarray(jnp.inf, jnp.float32)
    for (ax, ay), (bx, by) in np.asarray(walls, np.float32).tolist():
        ex, ey = bx - ax, by - ay
        px, py = pos[0] - ax, pos[1] - ay
        s = jnp.clip((px * ex + py * ey) * (1.0 / (ex * ex + ey * ey)), 0.0, 1.0)
        dx, dy = px - s * ex, py - s * ey
        best = jnp.minimum(best, dx * dx + dy * dy)
    return best


def overlaps(pos: jnp.ndarray, walls: np.ndarray, robot: RobotConfig) -> jnp.ndarray:
    """Whether a body centred at ``pos`` overlaps any wall (touching is allowed)."""
    return min_wall_distance_sq(pos, walls) < np.float32(robot.radius) ** 2


def move(
    pos: jnp.ndarray,
    heading: jnp.ndarray,
    action: jnp.ndarray,
    walls: np.ndarray,
    robot: RobotConfig,
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """One step with collision: (position, heading, bumped).

    ``action`` must already be clean (:func:`clean_action`). A move that would overlap a wall
    keeps the new heading and the old position (docs/model.md §4).
    """
    new_pos, new_heading = arc_move(pos, heading, action, robot)
    bumped = overlaps(new_pos, walls, robot)
    return jnp.where(bumped, pos, new_pos), new_heading, bumped
