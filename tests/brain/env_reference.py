"""A plain NumPy float32 oracle of the native env step (``env_world.h``), one robot at a time.

Every operation is one IEEE float32 operation in the C++ source's order: NumPy's float32
scalars round each product, sum, quotient and square root once, and :func:`fma32` rounds
``a * b + c`` once, exactly (a rational sum rounded to the nearest float32, ties to even).
The native library is built without FP contraction and with its own sines and cosines, so
its numbers are these on every CPU and compiler; a test compares the two bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

# The protocol's numbers, which env_world.h restates.
from hcce.world.protocol import (
    BOTH,
    DELAY,
    LEFT,
    NO_CHOICE,
    OS,
    PARKED,
    RESPONSE,
    REWARD,
    RIGHT,
    SAMPLE,
    SS,
)

F32 = np.float32
ZERO, ONE, INF = F32(0.0), F32(1.0), F32(np.inf)
PI = F32(np.pi)


def fma32(a: np.float32, b: np.float32, c: np.float32) -> np.float32:
    """``a * b + c`` rounded once to float32 (finite inputs)."""
    exact = Fraction(float(a)) * Fraction(float(b)) + Fraction(float(c))
    if exact == 0:  # the sign of an exact zero: -0 only for (-0) + (-0)
        product_negative_zero = (a == 0 or b == 0) and np.signbit(a) != np.signbit(b)
        return F32(-0.0) if product_negative_zero and c == 0 and np.signbit(c) else ZERO
    best = F32(float(exact))  # within an ulp (rounded twice); the neighbours decide
    for near in (np.nextafter(best, -INF), np.nextafter(best, INF)):
        d_near, d_best = abs(Fraction(float(near)) - exact), abs(Fraction(float(best)) - exact)
        even = int(near.view(np.uint32)) & 1 == 0
        if d_near < d_best or (d_near == d_best and even):
            best = near
    return best


def sincos(x: np.float32) -> tuple[np.float32, np.float32]:
    n = np.rint(x * F32(0.636619772367581343))
    r = fma32(-n, F32(1.57079601287841796875), x)
    r = fma32(-n, F32(3.13916473038261755779e-07), r)
    r = fma32(-n, F32(5.39030253500002e-15), r)
    r2 = r * r
    ps = fma32(r2, F32(2.75573192e-06), F32(-1.98412698e-04))
    ps = fma32(ps, r2, F32(8.33333333e-03))
    ps = fma32(ps, r2, F32(-1.66666667e-01))
    sr = fma32(ps * r2, r, r)
    pc = fma32(r2, F32(-2.75573192e-07), F32(2.48015873e-05))
    pc = fma32(pc, r2, F32(-1.38888889e-03))
    pc = fma32(pc, r2, F32(4.16666667e-02))
    pc = fma32(pc, r2, F32(-0.5))
    cr = fma32(pc, r2, ONE)
    return [(sr, cr), (cr, -sr), (-sr, -cr), (-cr, sr)][int(n) & 3]


def min_f(x, y):
    return x if x < y else y


def max_f(x, y):
    return x if x > y else y


def clip(x, lo, hi):
    return min_f(max_f(x, lo), hi)


@dataclass(frozen=True)
class World:
    """The ``world`` attribute (``hcce.brain.native_env.world_constants``), parsed."""

    radius: np.float32
    wheel_base: np.float32
    v_max: np.float32
    dt: np.float32
    distance_range: np.float32
    d0_sq: np.float32
    d_floor: np.float32
    cross_y: np.float32
    zone_x: np.float32
    junction_y: np.float32
    arm_reach: np.float32
    lamps: np.ndarray  # [2, 2]
    sources: np.ndarray  # [2, 2]
    sensor_cos: np.ndarray
    sensor_sin: np.ndarray
    walls: np.ndarray  # [S, 5]: ax, ay, ex, ey, 1 / (ex² + ey²)

    @classmethod
    def parse(cls, q: np.ndarray) -> World:
        q = np.asarray(q, F32)
        n = int(q[35])
        return cls(
            *q[:11],
            q[11:15].reshape(2, 2),
            q[15:19].reshape(2, 2),
            q[19:27],
            q[27:35],
            q[36 : 36 + 5 * n].reshape(n, 5),
        )


SIZE_NAMES = ("pair_steps", "cue_steps", "reward_steps", "trials", "hold_steps")
SIZE_NAMES += ("lifetime_steps", "motor_off", "motor_n", "motor_agent", "push_pull")
SIZE_NAMES += ("wm_off", "wm_n", "c_off", "c_n", "r_off", "r_n")  # env_world.h's Sizes


def min_wall_distance_sq(w: World, px, py):
    best = INF
    for ax, ay, ex, ey, inv in w.walls:
        qx, qy = px - ax, py - ay
        u = clip((qx * ex + qy * ey) * inv, ZERO, ONE)
        dx, dy = qx - u * ex, qy - u * ey
        best = min_f(best, dx * dx + dy * dy)
    return best


def light_law(w: World, ox, oy, ux, uy, src):
    vx, vy = src[0] - ox, src[1] - oy
    d2 = vx * vx + vy * vy
    cos_phi = (ux * vx + uy * vy) / max_f(np.sqrt(d2), w.d_floor)
    return clip(max_f(cos_phi, ZERO) / (ONE + d2 / w.d0_sq), ZERO, ONE)


def ray(w: World, ox, oy, ux, uy):
    best = INF
    for ax, ay, ex, ey, _ in w.walls:
        wx, wy = ax - ox, ay - oy
        denom = ux * ey - uy * ex
        parallel = abs(denom) < F32(1e-12)
        inv = ONE / (ONE if parallel else denom)
        t = (wx * ey - wy * ex) * inv
        u = (wx * uy - wy * ux) * inv
        if not parallel and t >= F32(-1e-6) and u >= ZERO and u <= ONE:
            best = min_f(best, max_f(t, ZERO))
    return best


def observe(w: World, z: dict, ef: np.ndarray, ei: np.ndarray, noise: np.ndarray) -> np.ndarray:
    pairs = 2 * z["trials"]
    cue = ei[11 + min(ei[1], pairs - 1)]
    s, c = sincos(ef[2])
    read = np.zeros(24, F32)
    for i in range(8):
        ux = c * w.sensor_cos[i] - s * w.sensor_sin[i]
        uy = s * w.sensor_cos[i] + c * w.sensor_sin[i]
        ox, oy = ef[0] + w.radius * ux, ef[1] + w.radius * uy
        read[i] = clip(ONE - ray(w, ox, oy, ux, uy) / w.distance_range, ZERO, ONE)
        if ei[2] < z["cue_steps"]:
            read[8 + i] = light_law(w, ox, oy, ux, uy, w.lamps[cue])
        if ei[3] == REWARD:
            read[16 + i] = light_law(w, ox, oy, ux, uy, w.sources[max(ei[4], 0)])
    if ei[3] == PARKED or ei[10] != 0:
        return np.zeros(24, F32)
    return np.array([clip(read[i] + noise[i], ZERO, ONE) for i in range(24)], F32)


def read_out(z: dict, readout: np.ndarray, acts: np.ndarray, lesioned) -> list:
    keep, v_max, n = ONE - lesioned, readout[0], z["motor_n"]
    total = [ZERO, ZERO]
    for i in range(n):
        a = acts[z["motor_off"] + i] * keep
        x = v_max * a if z["push_pull"] else F32(2.0) * a
        for j in range(2):
            p = x * readout[1 + j * n + i]
            total[j] = p if i == 0 else total[j] + p
    return [t if z["push_pull"] else v_max * (t - ONE) for t in total]


def correct_side(cue, strategy):
    return cue if strategy == SS else 1 - cue if strategy == OS else BOTH


def is_correct(choice, correct):
    return choice != NO_CHOICE and (correct == BOTH or choice == correct)


def wrap(heading):
    two_pi = F32(2.0) * PI
    m = np.fmod(heading + PI, two_pi)
    if m != 0 and (m < 0) != (two_pi < 0):
        m = m + two_pi
    return m - PI


def world_step(w: World, z: dict, schedule, wheels, ef: np.ndarray, ei: np.ndarray) -> dict:
    """One robot's world step, updating ``ef`` and ``ei`` in place; returns the step's info."""
    pairs = 2 * z["trials"]
    pair = ei[1]
    cue = ei[11 + min(pair, pairs - 1)]
    correct = correct_side(cue, schedule[min(pair, pairs - 1)])
    phase, done = ei[3], ei[10] != 0
    reward = ONE if phase == REWARD else ZERO
    free = phase <= RESPONSE and ei[2] >= z["hold_steps"] and not done
    v_l, v_r = (clip(ZERO if np.isnan(v) else v, -w.v_max, w.v_max) for v in wheels)
    v = F32(0.5) * (v_l + v_r)
    turn = (v_r - v_l) / w.wheel_base * w.dt
    half = F32(0.5) * turn
    sinc = ONE if half == 0 else sincos(half)[0] / half
    chord = v * w.dt * sinc
    mid_s, mid_c = sincos(ef[2] + half)
    nx, ny = ef[0] + chord * mid_c, ef[1] + chord * mid_s
    heading = wrap(ef[2] + turn)
    bumped = min_wall_distance_sq(w, nx, ny) < w.radius * w.radius
    moved = free and not bumped
    px, py = (nx, ny) if moved else (ef[0], ef[1])
    heading = heading if free else ef[2]
    bump = bumped and free
    in_zone = py >= w.cross_y and abs(px) >= w.zone_x
    chose = free and ei[4] == NO_CHOICE and in_zone
    choice = (RIGHT if px > 0 else LEFT) if chose else ei[4]
    y_start = ef[5 + 3 * min(pair, pairs - 1) + 1]
    stem = w.junction_y - y_start
    along_stem = clip(py - y_start, ZERO, stem)
    along_arm = min_f(abs(px), w.zone_x) if py >= w.cross_y else ZERO
    here = clip((along_stem + along_arm) / (stem + w.zone_x), ZERO, ONE)
    progress = ONE if chose else max_f(ef[3], here)
    info = dict(
        pair=pair,
        phase=phase,
        cue_side=cue,
        correct_side=correct,
        choice=choice,
        k=ei[2],
        chose=chose,
        rewarded=is_correct(choice, correct),
        bump=bump,
        pair_end=False,
        reward=reward,
        progress=progress,
        x=px,
        y=py,
        heading=heading,
    )
    if done:
        return info
    t, k = ei[0] + 1, ei[2] + 1
    pair_end = k == z["pair_steps"]
    info["pair_end"] = pair_end
    done_now = t >= z["lifetime_steps"]
    new_pair = pair + (1 if pair_end else 0)
    start = ef[5 + 3 * min(new_pair, pairs - 1) :][:3].copy()
    replace = pair_end and not done_now
    ef[0], ef[1], ef[2] = (start[0], start[1], start[2]) if replace else (px, py, heading)
    ef[3] = ZERO if pair_end else progress
    ei[0], ei[1], ei[2] = t, new_pair, 0 if pair_end else k
    ei[4] = NO_CHOICE if pair_end else choice
    ei[5] = 0 if pair_end else ei[5] + (1 if phase == REWARD else 0)
    ei[6] += 1 if bump else 0
    ei[7] = 1 if bump else 0
    ei[10] = 1 if done_now else 0
    new_cue = ei[11 + min(new_pair, pairs - 1)]
    new_correct = correct_side(new_cue, schedule[min(new_pair, pairs - 1)])
    if ei[4] != NO_CHOICE:
        rewarding = is_correct(ei[4], new_correct) and ei[5] < z["reward_steps"]
        new_phase = REWARD if rewarding else PARKED
    else:
        new_phase = SAMPLE if ei[2] < z["cue_steps"] else DELAY if ef[1] < w.cross_y else RESPONSE
    ei[3] = PARKED if done_now else new_phase
    ei[8], ei[9] = new_cue, new_correct
    ef[4] = ONE if ei[3] == REWARD else ZERO
    return info


def _add_pattern(f, fo, c, co, side, on, a, count):
    if not on or side < 0 or side > 1:
        return
    n = len(a)
    for i in range(n):
        f[fo + side * n + i] = f[fo + side * n + i] + a[i]
    c[co + side] += count


def measure(z: dict, arm_reach, s: dict, acts: np.ndarray, af: np.ndarray, ai: np.ndarray):
    pairs = 2 * z["trials"]
    valid = s["pair"] < pairs
    sided = s["choice"] in (LEFT, RIGHT)
    side = s["cue_side"] if s["correct_side"] == BOTH else s["correct_side"]
    sign = ONE if side == RIGHT else F32(-1.0) if side == LEFT else ZERO
    if valid and s["phase"] not in (REWARD, PARKED) and sign != 0:
        af[0] = af[0] + sign * s["x"] * (ONE / arm_reach)
        ai[1] += 1
    if s["bump"] and valid:
        ai[0] += 1
    if valid:
        p = s["pair"]
        af[1 + p] = af[1 + p] + s["reward"]
        af[1 + pairs + p] = max_f(af[1 + pairs + p], s["progress"])
        ai[2 + p], ai[2 + pairs + p] = s["choice"], 1 if s["rewarded"] else 0
        ai[2 + 2 * pairs + p], ai[2 + 3 * pairs + p] = s["cue_side"], s["correct_side"]
    fo, co = 1 + 2 * pairs, 2 + 4 * pairs
    if z["wm_n"]:
        wm = acts[z["wm_off"] : z["wm_off"] + z["wm_n"]]
        on = valid and s["phase"] in (DELAY, RESPONSE)
        _add_pattern(af, fo, ai, co, s["cue_side"], on, wm, 1)
        fo, co = fo + 2 * z["wm_n"], co + 2
    if z["c_n"]:
        n, buf = z["c_n"], fo + 2 * z["c_n"]
        if valid and s["phase"] == RESPONSE:
            for i in range(n):
                af[buf + i] = af[buf + i] + acts[z["c_off"] + i]
            ai[co + 2] += 1
        chose = valid and s["chose"] and sided
        _add_pattern(af, fo, ai, co, s["choice"], chose, af[buf : buf + n].copy(), ai[co + 2])
        if chose or s["pair_end"]:
            af[buf : buf + n] = ZERO
            ai[co + 2] = 0
        fo, co = fo + 3 * n, co + 3
    if z["r_n"]:
        r = acts[z["r_off"] : z["r_off"] + z["r_n"]]
        on = valid and s["phase"] == REWARD and sided
        _add_pattern(af, fo, ai, co, s["choice"], on, r, 1)


TRACE = ("x", "y", "heading", "bump", "reward", "phase", "cue_side", "correct_side", "choice")
TRACE += ("pair", "k", "progress")


@dataclass(frozen=True)
class Constants:
    """A call's attributes (``hcce.brain.native_env.EnvConstants``), parsed once."""

    w: World
    z: dict
    readout: np.ndarray

    @classmethod
    def parse(cls, world, sizes, readout) -> Constants:
        z = dict(zip(SIZE_NAMES, (int(v) for v in sizes), strict=True))
        return cls(World.parse(world), z, np.asarray(readout, F32))


def robot_step(k: Constants, acts, lesioned, schedule, noise, ef, ei, af, ai):
    """One robot's step after its brain's (``env_world.h``'s ``robot_step``): ``ef``, ``ei``,
    ``af``, ``ai`` updated in place; returns the next observation and the step's record."""
    w, z = k.w, k.z
    wheels = read_out(z, k.readout, acts, F32(lesioned))
    info = world_step(w, z, schedule, wheels, ef, ei)
    measure(z, w.arm_reach, info, acts, af, ai)
    obs = observe(w, z, ef, ei, noise)
    return obs, np.array([F32(info[f]) for f in TRACE], F32)
