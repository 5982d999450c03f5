"""Kinematics and collision of the robot body against arithmetic (docs/model.md §4)."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hcce.world import RobotConfig, build_maze
from hcce.world.config import MazeConfig
from hcce.world.robot import arc_move, clean_action, move, overlaps

ROBOT = RobotConfig()
WALLS = build_maze(MazeConfig()).walls


@functools.partial(jax.jit, static_argnames="n")
def drive(pos, heading, action, n: int):
    """n steps of the same wheel speeds, with the maze walls; returns pose and bump count."""

    def body(carry, _):
        p, h, bumps = carry
        p, h, b = move(p, h, clean_action(action, ROBOT), WALLS, ROBOT)
        return (p, h, bumps + b), None

    (p, h, bumps), _ = jax.lax.scan(body, (pos, heading, jnp.int32(0)), None, length=n)
    return p, h, bumps


def f32(*values):
    return jnp.asarray(values, jnp.float32)


@pytest.mark.parametrize(("v", "heading"), [(0.1, math.pi / 2), (0.144, math.pi / 2), (-0.05, 1.3)])
def test_straight_driving_ends_where_arithmetic_says(v: float, heading: float) -> None:
    n = 20
    start = np.array([0.0, 0.2])
    p, h, bumps = drive(f32(*start), jnp.float32(heading), f32(v, v), n)
    expected = start + n * v * ROBOT.dt * np.array([math.cos(heading), math.sin(heading)])
    np.testing.assert_allclose(np.asarray(p), expected, atol=1e-6)
    assert float(h) == pytest.approx(heading, abs=1e-6)
    assert int(bumps) == 0


def test_spin_keeps_the_position() -> None:
    v, n = 0.1, 7
    p, h, bumps = drive(f32(0.01, 0.3), jnp.float32(0.0), f32(-v, v), n)
    np.testing.assert_allclose(np.asarray(p), [0.01, 0.3], atol=1e-7)
    turn = n * (2 * v / ROBOT.wheel_base) * ROBOT.dt
    wrapped = (turn + math.pi) % (2 * math.pi) - math.pi
    assert float(h) == pytest.approx(wrapped, abs=1e-5)
    assert int(bumps) == 0


@pytest.mark.parametrize(("v_l", "v_r"), [(0.08, 0.12), (0.144, 0.0), (0.03, -0.01), (0.1, 0.1001)])
def test_arc_matches_the_closed_form(v_l: float, v_r: float) -> None:
    x0, y0, th0, n = 0.0, 0.68, 0.4, 5  # in the cross-corridor, clear of walls
    v, w = (v_l + v_r) / 2, (v_r - v_l) / ROBOT.wheel_base
    th = th0 + n * w * ROBOT.dt
    radius = v / w
    expected = [
        x0 + radius * (math.sin(th) - math.sin(th0)),
        y0 - radius * (math.cos(th) - math.cos(th0)),
    ]
    p, h = jnp.asarray([x0, y0], jnp.float32), jnp.float32(th0)
    for _ in range(n):
        p, h = arc_move(p, h, f32(v_l, v_r), ROBOT)
    np.testing.assert_allclose(np.asarray(p), expected, atol=2e-6)
    assert float(h) == pytest.approx(th, abs=1e-5)


def test_speeds_are_clipped_and_nan_is_zero() -> None:
    np.testing.assert_allclose(np.asarray(clean_action(f32(1.0, -1.0), ROBOT)), [0.144, -0.144])
    np.testing.assert_allclose(np.asarray(clean_action(f32(np.nan, 0.05), ROBOT)), [0.0, 0.05])
    # A NaN wheel drives like a stopped wheel, and the pose stays finite.
    p_nan, h_nan, _ = drive(f32(0.0, 0.2), jnp.float32(1.0), f32(np.nan, 0.1), 3)
    p_zero, h_zero, _ = drive(f32(0.0, 0.2), jnp.float32(1.0), f32(0.0, 0.1), 3)
    np.testing.assert_array_equal(np.asarray(p_nan), np.asarray(p_zero))
    assert float(h_nan) == float(h_zero)
    assert np.all(np.isfinite(np.asarray(p_nan)))


def test_a_move_into_a_wall_keeps_rotation_reverts_translation_and_bumps() -> None:
    # Touching the left stem wall (x = -0.075), facing it, turning slightly while pushing.
    start = f32(-0.075 + ROBOT.radius, 0.3)
    p, h, bumps = drive(start, jnp.float32(math.pi), f32(0.14, 0.144), 1)
    np.testing.assert_array_equal(np.asarray(p), np.asarray(start))
    expected_h = math.pi + (0.144 - 0.14) / ROBOT.wheel_base * ROBOT.dt
    wrapped = (expected_h + math.pi) % (2 * math.pi) - math.pi
    assert float(h) == pytest.approx(wrapped, abs=1e-6)
    assert int(bumps) == 1
    # Five more pushes: five more bumps, never an overlap.
    p, _, bumps = drive(start, jnp.float32(math.pi), f32(0.144, 0.144), 5)
    assert int(bumps) == 5
    assert not bool(overlaps(p, WALLS, ROBOT))


def test_driving_up_the_stem_stops_at_the_far_wall() -> None:
    p, _, bumps = drive(f32(0.0, 0.05), jnp.float32(math.pi / 2), f32(0.144, 0.144), 60)
    far = 0.75 - ROBOT.radius
    # It got within one step of the far wall, stayed clear of it and bumped on the rest.
    assert far - 0.0144 <= float(p[1]) <= far
    assert int(bumps) == 60 - int((float(p[1]) - 0.05) / 0.0144 + 0.5)
