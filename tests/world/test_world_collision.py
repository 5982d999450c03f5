"""Property tests of the body/wall collision (docs/model.md §4), against a float64 NumPy oracle.

For random starting poses and wheel-speed sequences: the robot never ends a step overlapping
a wall, every reverted move is exactly one bump (and every bump a reverted move), and a robot
pressed against a wall can always turn away and leave it.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hcce.world import RobotConfig, build_maze
from hcce.world.config import MazeConfig
from hcce.world.maze import point_segment_distance
from hcce.world.robot import arc_move, clean_action, move

ROBOT = RobotConfig()
WALLS = build_maze(MazeConfig()).walls
STEPS, SPIN_STEPS, PRESS_STEPS = 30, 8, 60
EPS = 1e-6  # float32 slack when comparing with the float64 oracle


@jax.jit
def trace(pos, heading, actions):
    """Per step: the proposed (wall-free) pose, the pose after collision, the bump flag."""

    def body(carry, action):
        p, h = carry
        action = clean_action(action, ROBOT)
        proposal, turned = arc_move(p, h, action, ROBOT)
        p, h, bumped = move(p, h, action, WALLS, ROBOT)
        return (p, h), (proposal, turned, p, h, bumped)

    _, out = jax.lax.scan(body, (pos, heading), actions)
    return out


def clearance(points: np.ndarray) -> np.ndarray:
    """Float64 distance from each centre to the nearest wall."""
    return point_segment_distance(np.asarray(points, np.float64), WALLS.astype(np.float64)).min(-1)


margin = ROBOT.radius + 1e-4
stem = st.tuples(st.floats(-0.075 + margin, 0.075 - margin), st.floats(margin, 0.6), st.just(0))
cross = st.tuples(
    st.floats(-0.35 + margin, 0.35 - margin), st.floats(0.6 + margin, 0.75 - margin), st.just(1)
)
speeds = st.floats(-0.25, 0.25, width=32)  # beyond ±v_max too: clipped
actions = st.lists(st.tuples(speeds, speeds), min_size=STEPS, max_size=STEPS)


@given(start=st.one_of(stem, cross), heading=st.floats(-math.pi, math.pi), seq=actions)
def test_no_overlap_and_every_reverted_move_is_one_bump(start, heading, seq) -> None:
    x, y, _ = start
    proposal, turned, pos, hd, bumped = (
        np.asarray(a) for a in trace(jnp.float32([x, y]), jnp.float32(heading), jnp.float32(seq))
    )
    assert np.all(clearance(pos) >= ROBOT.radius - EPS)
    previous = np.vstack([np.float32([x, y]), pos[:-1]])
    would_overlap = clearance(proposal) < ROBOT.radius
    clear_cut = np.abs(clearance(proposal) - ROBOT.radius) > EPS
    np.testing.assert_array_equal(bumped[clear_cut], would_overlap[clear_cut])
    np.testing.assert_array_equal(pos[bumped], previous[bumped])  # translation reverted
    np.testing.assert_array_equal(pos[~bumped], proposal[~bumped])  # or taken whole
    np.testing.assert_array_equal(hd, turned)  # the rotation is always kept


@jax.jit
def press_then_turn_away(pos, heading):
    """Drive straight into a wall, then spin to face away from it, then drive one step."""
    full = jnp.float32([ROBOT.v_max, ROBOT.v_max])

    def press(carry, v):
        p, h, _ = carry
        p, h, b = move(p, h, jnp.stack([v, v]), WALLS, ROBOT)
        return (p, h, b), None

    # Full speed until the wall stops it, then ever slower (halving) to close the last gap.
    slow = ROBOT.v_max * 0.5 ** jnp.repeat(jnp.arange(1, 13, dtype=jnp.float32), 3)
    v = jnp.concatenate([jnp.full(PRESS_STEPS, ROBOT.v_max, jnp.float32), slow])
    (p, h, last_bump), _ = jax.lax.scan(press, (pos, heading, False), v)
    # Away: the sum of the unit normals of the walls the body touches (a corner's bisector).
    a, b = jnp.asarray(WALLS[:, 0]), jnp.asarray(WALLS[:, 1])
    s = jnp.clip(jnp.sum((p - a) * (b - a), -1) / jnp.sum((b - a) ** 2, -1), 0, 1)
    off = p - (a + s[:, None] * (b - a))
    dist = jnp.linalg.norm(off, axis=-1)
    touching = dist < ROBOT.radius + 1e-4
    away = jnp.sum(jnp.where(touching[:, None], off / dist[:, None], 0.0), 0)
    turn = (jnp.arctan2(away[1], away[0]) - h + jnp.pi) % (2 * jnp.pi) - jnp.pi
    v = turn * ROBOT.wheel_base / (2 * SPIN_STEPS * ROBOT.dt)
    spin_action = jnp.stack([-v, v])

    def spin(carry, _):
        q, g = carry
        q, g, bump = move(q, g, spin_action, WALLS, ROBOT)
        return (q, g), (q, bump)

    (q, g), (spun, spin_bumps) = jax.lax.scan(spin, (p, h), None, length=SPIN_STEPS)
    q2, _, leave_bump = move(q, g, full, WALLS, ROBOT)
    return p, last_bump, touching, spun, spin_bumps, q2, leave_bump


@given(start=st.one_of(stem, cross), heading=st.floats(-math.pi, math.pi))
def test_a_robot_pressed_against_a_wall_can_turn_away(start, heading) -> None:
    x, y, _ = start
    p, last_bump, touching, spun, spin_bumps, q2, leave_bump = (
        np.asarray(a) for a in press_then_turn_away(jnp.float32([x, y]), jnp.float32(heading))
    )
    assert bool(last_bump) and touching.any()  # pressed against a wall
    assert not spin_bumps.any()  # a disk never bumps by turning
    np.testing.assert_array_equal(spun, np.broadcast_to(p, spun.shape))
    assert not bool(leave_bump)  # and it drives away
    assert clearance(q2[None])[0] > clearance(p[None])[0]
