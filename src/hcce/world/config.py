"""Static configuration of the robot world (docs/model.md §4): frozen, hashable dataclasses.

Every number of the robot, its sensors, the T-maze and the delayed-response protocol lives
here, with the docs/model.md §4 defaults (SI units: metres, seconds, radians unless a name says
``_deg``). Configs are static: they are passed to jitted functions as static arguments, so
any change recompiles. What varies per robot or per lifetime at run time (the strategy
schedule) is a traced parameter instead (:mod:`hcce.world.protocol`).

Construction validates the numbers and raises a one-line :class:`ValueError` naming the
offending field, so a bad maze never reaches the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hcce.errors import HcceError


class WorldConfigError(HcceError):
    """A robot, sensor, maze or protocol setting out of its range."""


@dataclass(frozen=True)
class RobotConfig:
    """A Khepera-sized differential-drive robot (docs/model.md §4)."""

    radius: float = 0.0275  # body radius, m
    wheel_base: float = 0.053  # distance between the wheels, m
    v_max: float = 0.144  # maximum wheel speed, m/s
    dt: float = 0.1  # control step, s

    def __post_init__(self) -> None:
        for name in ("radius", "wheel_base", "v_max", "dt"):
            if not getattr(self, name) > 0:
                raise WorldConfigError(f"RobotConfig.{name} must be > 0, got {getattr(self, name)}")
        # A step longer than the radius could jump the body through a zero-thickness wall.
        if self.v_max * self.dt >= self.radius:
            raise WorldConfigError(
                f"RobotConfig.v_max*dt = {self.v_max * self.dt:.4g} m must be below the "
                f"radius {self.radius} m (a step could tunnel through a wall)"
            )


@dataclass(frozen=True)
class SensorConfig:
    """8 distance, 8 light and 8 reward sensors around the body (docs/model.md §4)."""

    distance_range: float = 0.06  # ray length from the body surface, m
    light_d0: float = 0.1  # distance scale of the light law max(0,cos φ)/(1+(d/d0)^2), m
    noise_sigma: float = 0.01  # std of the Gaussian noise added to every reading

    def __post_init__(self) -> None:
        if not self.distance_range > 0:
            raise WorldConfigError(
                f"SensorConfig.distance_range must be > 0, got {self.distance_range}"
            )
        if not self.light_d0 > 0:
            raise WorldConfigError(f"SensorConfig.light_d0 must be > 0, got {self.light_d0}")
        if not self.noise_sigma >= 0:
            raise WorldConfigError(f"SensorConfig.noise_sigma must be >= 0, got {self.noise_sigma}")


@dataclass(frozen=True)
class MazeConfig:
    """The T-maze of model.md §4; the stem's bottom centre is the origin, the stem points up (+y).

    The stem spans ``x in [-stem_width/2, stem_width/2]``, ``y in [0, stem_length]``; the
    cross-corridor spans ``x in [-arm_reach, arm_reach]``, ``y in [stem_length, stem_length +
    arm_width]``. The last ``end_zone_length`` of each arm is its end zone; each arm's reward
    source sits on the far wall above the end-zone centre; the cue lamps sit on the stem's left
    and right walls at ``lamp_height``.
    """

    stem_length: float = 0.60
    stem_width: float = 0.15
    arm_width: float = 0.15  # width of the cross-corridor
    arm_reach: float = 0.35  # how far each arm reaches from the stem's axis
    end_zone_length: float = 0.10
    lamp_height: float = 0.15
    start_x: float = 0.0
    start_y: float = 0.05
    start_heading: float = math.pi / 2  # facing up the stem
    jitter_xy: float = 0.01  # start position jitter, uniform in ±jitter_xy per axis, m
    jitter_heading_deg: float = 5.0  # start heading jitter, uniform in ±, degrees

    def __post_init__(self) -> None:
        for name in ("stem_length", "stem_width", "arm_width", "arm_reach", "end_zone_length"):
            if not getattr(self, name) > 0:
                raise WorldConfigError(f"MazeConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.jitter_xy >= 0 or not self.jitter_heading_deg >= 0:
            raise WorldConfigError("MazeConfig.jitter_xy and jitter_heading_deg must be >= 0")
        if self.arm_reach <= self.stem_width / 2:
            raise WorldConfigError(
                f"MazeConfig.arm_reach {self.arm_reach} m must exceed half the stem width "
                f"{self.stem_width / 2} m"
            )
        if self.end_zone_length > self.arm_reach - self.stem_width / 2:
            raise WorldConfigError(
                f"MazeConfig.end_zone_length {self.end_zone_length} m is longer than the arm "
                f"beyond the stem ({self.arm_reach - self.stem_width / 2:.4g} m)"
            )
        if not 0 < self.lamp_height < self.stem_length:
            raise WorldConfigError(
                f"MazeConfig.lamp_height {self.lamp_height} m must lie inside the stem "
                f"(0, {self.stem_length})"
            )


@dataclass(frozen=True)
class WorldConfig:
    """Robot + sensors + maze + the delayed-response protocol constants (docs/model.md §4).

    ``pair_steps`` is M (steps of one sample-response pair), ``trials`` is T (two pairs each),
    so a lifetime is ``2*T*M`` steps. ``hold_steps`` holds the robot still from each pair's
    start.
    """

    robot: RobotConfig = field(default_factory=RobotConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    maze: MazeConfig = field(default_factory=MazeConfig)
    pair_steps: int = 200  # M
    cue_steps: int = 15
    reward_steps: int = 10
    trials: int = 6  # T
    hold_steps: int = 0

    def __post_init__(self) -> None:
        for name in ("pair_steps", "cue_steps", "reward_steps", "trials", "hold_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise WorldConfigError(f"WorldConfig.{name} must be an int, got {value!r}")
        for name in ("pair_steps", "cue_steps", "reward_steps", "trials"):
            if getattr(self, name) < 1:
                raise WorldConfigError(
                    f"WorldConfig.{name} must be >= 1, got {getattr(self, name)}"
                )
        if self.pair_steps <= self.cue_steps:
            raise WorldConfigError(
                f"WorldConfig.pair_steps (M={self.pair_steps}) must be longer than the cue "
                f"(cue_steps={self.cue_steps})"
            )
        if not 0 <= self.hold_steps < self.pair_steps:
            raise WorldConfigError(
                f"WorldConfig.hold_steps {self.hold_steps} must be in [0, M={self.pair_steps})"
            )
        _check_fits(self.robot, self.maze)

    @property
    def n_pairs(self) -> int:
        return 2 * self.trials

    @property
    def lifetime_steps(self) -> int:
        """2·T·M, the length of one lifetime (eq. 3)."""
        return 2 * self.trials * self.pair_steps


def _check_fits(robot: RobotConfig, maze: MazeConfig) -> None:
    """The robot must fit the corridors and start clear of the walls, whatever the jitter."""
    diameter = 2 * robot.radius
    for name in ("stem_width", "arm_width"):
        if getattr(maze, name) <= diameter:
            raise WorldConfigError(
                f"MazeConfig.{name} {getattr(maze, name)} m is not wider than the robot "
                f"(diameter {diameter} m)"
            )
    x_room = maze.stem_width / 2 - robot.radius - abs(maze.start_x) - maze.jitter_xy
    y_low = maze.start_y - maze.jitter_xy - robot.radius
    y_high = maze.start_y + maze.jitter_xy + robot.radius
    if x_room < 0 or y_low < 0 or y_high > maze.stem_length:
        raise WorldConfigError(
            f"MazeConfig start ({maze.start_x}, {maze.start_y}) with jitter {maze.jitter_xy} m "
            f"puts the robot into a wall"
        )
