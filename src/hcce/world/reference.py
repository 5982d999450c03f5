"""Plain NumPy (float64) reference of the world step (docs/model.md §2 "tests against oracles", §4).

Written for reading, not speed: loops over sensors and walls, the textbook arc formula with a
branch for straight motion, the protocol as ``if`` statements. The JAX env must match it;
``hcce bench world`` measures against it. Randomness is not re-implemented: the caller passes
the lifetime's cue sides and start poses (from the JAX ``reset``) and each observation's noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.maze import build_maze, point_segment_distance


def arc(pos: np.ndarray, heading: float, v_l: float, v_r: float, wheel_base: float, dt: float):
    """Exact differential-drive motion: ``x + R(sin θ' − sin θ)``, ``y − R(cos θ' − cos θ)``."""
    v, w = (v_l + v_r) / 2, (v_r - v_l) / wheel_base
    new_heading = heading + w * dt
    if abs(w) < 1e-12:
        new = pos + v * dt * np.array([math.cos(heading), math.sin(heading)])
    else:
        r = v / w
        new = pos + r * np.array(
            [math.sin(new_heading) - math.sin(heading), math.cos(heading) - math.cos(new_heading)]
        )
    return new, (new_heading + math.pi) % (2 * math.pi) - math.pi


def readings(config: WorldConfig, pos, heading, lamp, source) -> np.ndarray:
    """Noise-free distance[8], light[8], reward[8]; ``lamp``/``source`` None when off."""
    walls = build_maze(config.maze).walls.astype(np.float64)
    r, s = config.robot.radius, config.sensors
    out = np.zeros(24)
    for i in range(8):
        a = heading + i * math.pi / 4
        u = np.array([math.cos(a), math.sin(a)])
        o = pos + r * u
        best = math.inf
        for (ax, ay), (bx, by) in walls:
            e = np.array([bx - ax, by - ay])
            w = np.array([ax, ay]) - o
            denom = u[0] * e[1] - u[1] * e[0]
            if abs(denom) < 1e-12:
                continue
            t = (w[0] * e[1] - w[1] * e[0]) / denom
            along = (w[0] * u[1] - w[1] * u[0]) / denom
            if t >= -1e-6 and 0 <= along <= 1:
                best = min(best, max(t, 0.0))
        out[i] = min(1.0, max(0.0, 1 - best / s.distance_range))
        for block, point in ((1, lamp), (2, source)):
            if point is None:
                continue
            vec = np.asarray(point, float) - o
            d = float(np.linalg.norm(vec))
            out[8 * block + i] = min(1.0, max(0.0, u @ vec / d) / (1 + (d / s.light_d0) ** 2))
    return out


@dataclass
class ReferenceEnv:
    """One robot through one lifetime, step by step (float64)."""

    config: WorldConfig
    cue_sides: np.ndarray  # (2T,)
    start_poses: np.ndarray  # (2T, 3)
    schedule: np.ndarray  # (2T,)
    pair: int = 0
    k: int = 0
    choice: int = P.NO_CHOICE
    reward_count: int = 0
    progress: float = 0.0
    bumps: int = 0
    pos: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = 0.0

    def __post_init__(self) -> None:
        self._place()

    def _place(self) -> None:
        self.pos = np.array(self.start_poses[self.pair, :2], float)
        self.heading = float(self.start_poses[self.pair, 2])

    def correct(self) -> int:
        cue, strategy = int(self.cue_sides[self.pair]), int(self.schedule[self.pair])
        return {P.SS: cue, P.OS: 1 - cue, P.ANY: P.BOTH}[strategy]

    def phase(self) -> int:
        if self.pair >= self.config.n_pairs:
            return P.PARKED
        if self.choice != P.NO_CHOICE:
            ok = self.correct() in (P.BOTH, self.choice)
            return P.REWARD if ok and self.reward_count < self.config.reward_steps else P.PARKED
        if self.k < self.config.cue_steps:
            return P.SAMPLE
        return P.DELAY if self.pos[1] < build_maze(self.config.maze).cross_y else P.RESPONSE

    def observe(self, noise: np.ndarray) -> np.ndarray:
        phase = self.phase()
        if phase == P.PARKED:
            return np.zeros(24)
        geo = build_maze(self.config.maze)
        lamp = geo.lamps[int(self.cue_sides[self.pair])] if self.k < self.config.cue_steps else None
        source = geo.reward_sources[self.choice] if phase == P.REWARD else None
        clean = readings(self.config, self.pos, self.heading, lamp, source)
        return np.clip(clean + noise, 0.0, 1.0)

    def step(self, action) -> dict:
        """Apply one action (m/s); return this step's reward, phase, bump, choice, progress."""
        cfg, geo = self.config, build_maze(self.config.maze)
        phase = self.phase()
        reward = 1.0 if phase == P.REWARD else 0.0
        bump = chose = False
        if phase <= P.RESPONSE and self.k >= cfg.hold_steps:
            v = [
                0.0 if math.isnan(x) else min(cfg.robot.v_max, max(-cfg.robot.v_max, x))
                for x in np.asarray(action, float)
            ]
            new, self.heading = arc(self.pos, self.heading, *v, cfg.robot.wheel_base, cfg.robot.dt)
            clearance = point_segment_distance(new, geo.walls.astype(np.float64)).min()
            bump = bool(clearance < cfg.robot.radius)
            if not bump:
                self.pos = new
            if (
                self.choice == P.NO_CHOICE
                and self.pos[1] >= geo.cross_y
                and abs(self.pos[0]) >= geo.zone_x
            ):
                self.choice, chose = (P.RIGHT if self.pos[0] > 0 else P.LEFT), True
        y0 = self.start_poses[self.pair, 1]
        stem = geo.junction[1] - y0
        here = min(max(self.pos[1] - y0, 0.0), stem)
        if self.pos[1] >= geo.cross_y:
            here += min(abs(self.pos[0]), geo.zone_x)
        self.progress = 1.0 if chose else max(self.progress, min(1.0, here / (stem + geo.zone_x)))
        self.reward_count += phase == P.REWARD
        self.bumps += bump
        out = {
            "reward": reward,
            "phase": phase,
            "bump": bump,
            "choice": self.choice,
            "chose": chose,
            "progress": self.progress,
            "pos": self.pos.copy(),
        }
        self.k += 1
        if self.k == cfg.pair_steps:
            self.pair, self.k = self.pair + 1, 0
            self.choice, self.reward_count, self.progress = P.NO_CHOICE, 0, 0.0
            if self.pair < cfg.n_pairs:
                self._place()
        return out
