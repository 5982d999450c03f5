"""Bad input gives a clear, one-line error naming the offending item (docs/model.md §4)."""

from __future__ import annotations

import numpy as np
import pytest

from hcce.world import (
    MazeConfig,
    RobotConfig,
    SensorConfig,
    WorldConfig,
    build_maze,
    make_params,
    strategy_schedule,
)


@pytest.mark.parametrize("field", ["stem_width", "arm_width"])
def test_a_corridor_narrower_than_the_robot_is_refused(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        WorldConfig(maze=MazeConfig(**{field: 0.05}))
    with pytest.raises(ValueError, match=field):  # as wide as the robot: no room to move
        WorldConfig(maze=MazeConfig(**{field: 0.055}))


def test_a_robot_wider_than_the_corridor_is_refused() -> None:
    with pytest.raises(ValueError, match="stem_width"):
        WorldConfig(robot=RobotConfig(radius=0.08, wheel_base=0.1))


def test_m_shorter_than_the_cue_is_refused() -> None:
    with pytest.raises(ValueError, match=r"pair_steps \(M=10\).*cue_steps=15"):
        WorldConfig(pair_steps=10)
    with pytest.raises(ValueError, match="pair_steps"):
        WorldConfig(pair_steps=15)
    with pytest.raises(ValueError, match="hold_steps"):
        WorldConfig(pair_steps=50, hold_steps=50)


@pytest.mark.parametrize("name", ["xx", "SSS", "", "left"])
def test_an_unknown_strategy_name_is_refused(name: str) -> None:
    cfg = WorldConfig()
    with pytest.raises(ValueError, match=f"unknown strategy {name!r}"):
        make_params(cfg, name)
    with pytest.raises(ValueError, match="unknown strategy"):
        strategy_schedule(["ss"] * 11 + [name], cfg)


def test_strategy_schedules() -> None:
    cfg = WorldConfig()
    assert strategy_schedule("os", cfg).tolist() == [1] * 12
    assert strategy_schedule("ANY", cfg).tolist() == [2] * 12
    assert strategy_schedule(["ss"] * 6 + ["os"] * 6, cfg).tolist() == [0] * 6 + [1] * 6
    with pytest.raises(ValueError, match="one entry per pair"):
        strategy_schedule(["ss", "os"], cfg)
    with pytest.raises(ValueError, match="unknown strategy id 7"):
        strategy_schedule(7, cfg)
    assert make_params(cfg, "os", batch=3).schedule.shape == (3, 12)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: RobotConfig(v_max=0.5), "tunnel"),
        (lambda: RobotConfig(dt=0.0), "dt"),
        (lambda: SensorConfig(noise_sigma=-1.0), "noise_sigma"),
        (lambda: MazeConfig(end_zone_length=0.5), "end_zone_length"),
        (lambda: MazeConfig(lamp_height=0.7), "lamp_height"),
        (lambda: WorldConfig(maze=MazeConfig(start_y=0.02)), "start"),
        (lambda: WorldConfig(trials=0), "trials"),
        (lambda: WorldConfig(pair_steps=200.0), "pair_steps"),
    ],
)
def test_other_bad_numbers_are_refused(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_the_default_maze_is_design_section_4() -> None:
    geo = build_maze(MazeConfig())
    np.testing.assert_allclose(geo.end_zones, [[-0.35, 0.6, -0.25, 0.75], [0.25, 0.6, 0.35, 0.75]])
    np.testing.assert_allclose(geo.reward_sources, [[-0.3, 0.75], [0.3, 0.75]])
    np.testing.assert_allclose(geo.lamps, [[-0.075, 0.15], [0.075, 0.15]])
    assert geo.walls.shape == (8, 2, 2) and geo.cross_y == pytest.approx(0.6)
    cfg = WorldConfig()
    assert cfg.lifetime_steps == 2400 and cfg.n_pairs == 12
    assert hash(cfg) == hash(WorldConfig())  # static: usable as a jit static argument
