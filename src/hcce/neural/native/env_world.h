// The closed loop's per-step work outside the brain for one robot (docs/model.md §4, §5):
// the motor read-out, the world step with the next observation, the measures' update.
// Shared by env_step.cc (one call a step) and brain_step.cc (a whole lifetime a call), so
// both compute the same numbers bit for bit. See env_step.cc for the model and the buffers.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

namespace hcce_env {
namespace {  // each including file its own copy: no symbol crosses the library


// Phases, sides and strategies as hcce.world.protocol numbers them.
constexpr int32_t kSample = 0, kDelay = 1, kResponse = 2, kReward = 3, kParked = 4;
constexpr int32_t kLeft = 0, kRight = 1, kBoth = 2, kNoChoice = -1;
constexpr int32_t kSS = 0, kOS = 1;
constexpr int kObs = 24, kSensors = 8;
constexpr float kPi = 3.14159265358979323846f;

// sin and cos of one float, by this file's own code: the reduction r = x - n·π/2 in three
// parts (exact for |x| < ~10^4, which headings wrapped to [-π, π) and half-turns are) and
// minimax-free Taylor polynomials on |r| <= π/4 (error < 1 ulp-ish in float32). Written with
// explicit fmaf, built with -ffp-contract=off: the same bits on every CPU and compiler.
struct SinCos {
  float s, c;
};

inline SinCos sincos_f(float x) {
  const float n = std::nearbyint(x * 0.636619772367581343f);  // x / (π/2)
  float r = std::fmaf(-n, 1.57079601287841796875f, x);
  r = std::fmaf(-n, 3.13916473038261755779e-07f, r);
  r = std::fmaf(-n, 5.39030253500002e-15f, r);
  const float r2 = r * r;
  // sin r = r (1 - r²/6 + r⁴/120 - r⁶/5040 + r⁸/362880)
  float ps = std::fmaf(r2, 2.75573192e-06f, -1.98412698e-04f);
  ps = std::fmaf(ps, r2, 8.33333333e-03f);
  ps = std::fmaf(ps, r2, -1.66666667e-01f);
  const float sr = std::fmaf(ps * r2, r, r);
  // cos r = 1 - r²/2 + r⁴/24 - r⁶/720 + r⁸/40320 - r¹⁰/3628800
  float pc = std::fmaf(r2, -2.75573192e-07f, 2.48015873e-05f);
  pc = std::fmaf(pc, r2, -1.38888889e-03f);
  pc = std::fmaf(pc, r2, 4.16666667e-02f);
  pc = std::fmaf(pc, r2, -0.5f);
  const float cr = std::fmaf(pc, r2, 1.0f);
  switch (static_cast<int64_t>(n) & 3) {
    case 0: return {sr, cr};
    case 1: return {cr, -sr};
    case 2: return {-sr, -cr};
    default: return {-cr, sr};
  }
}

// The world's constants (attribute "world", float32 as hcce.brain.native_env computes them,
// so that each constant is the value the XLA step folds in): radius, wheel base, v_max, dt,
// distance range, d0², D_FLOOR, cross_y, zone_x, junction_y, arm_reach, lamps [2][2],
// reward sources [2][2], the sensors' cos [8] and sin [8], the wall count S, then per wall
// ax, ay, ex, ey, 1 / (ex² + ey²).
constexpr int kWorldHead = 11 + 4 + 4 + 16 + 1;
struct World {
  float radius, wheel_base, v_max, dt, distance_range, d0_sq, d_floor, cross_y, zone_x;
  float junction_y, arm_reach;
  float lamps[2][2], sources[2][2], sensor_cos[8], sensor_sin[8];
  int n_walls;
  float walls[8][5];
};

// Integer constants (attribute "sizes").
struct Sizes {
  int64_t pair_steps, cue_steps, reward_steps, trials, hold_steps, lifetime_steps;
  int64_t motor_off, motor_n, motor_agent, readout_push_pull;
  int64_t wm_off, wm_n, c_off, c_n, r_off, r_n;  // recorded agents (n = 0: measure off)
};

// Offsets inside the packed rows.
constexpr int kEx = 0, kEy = 1, kEheading = 2, kEprogress = 3, kEreward = 4, kEposes = 5;
constexpr int kIt = 0, kIpair = 1, kIk = 2, kIphase = 3, kIchoice = 4, kIrc = 5, kIbumps = 6;
constexpr int kIbump = 7, kIcue = 8, kIcorrect = 9, kIdone = 10, kIcues = 11;

inline int64_t clamp_pair(int64_t pair, int64_t n_pairs) {
  return pair < n_pairs - 1 ? pair : n_pairs - 1;
}

inline int32_t correct_side(int32_t cue, int32_t strategy) {
  return strategy == kSS ? cue : strategy == kOS ? 1 - cue : kBoth;
}

inline bool is_correct(int32_t choice, int32_t correct) {
  return choice != kNoChoice && (correct == kBoth || choice == correct);
}

// min and max as x86's minss/maxss compute them (the second operand on a tie, e.g. -0 and +0,
// or where the first is NaN; the world never makes a NaN): written out, so every build
// computes the same whatever its libm, and inlined, where std::fmin and std::fmax were calls
// into libm (~3% of a native closed-loop step).
inline float min_f(float x, float y) { return x < y ? x : y; }
inline float max_f(float x, float y) { return x > y ? x : y; }

inline float clip(float x, float lo, float hi) { return min_f(max_f(x, lo), hi); }

// Squared distance from (px, py) to the nearest wall (hcce.world.robot.min_wall_distance_sq).
inline float min_wall_distance_sq(const World& w, float px, float py) {
  float best = INFINITY;
  for (int s = 0; s < w.n_walls; ++s) {
    const float ax = w.walls[s][0], ay = w.walls[s][1], ex = w.walls[s][2], ey = w.walls[s][3];
    const float qx = px - ax, qy = py - ay;
    const float u = clip((qx * ex + qy * ey) * w.walls[s][4], 0.0f, 1.0f);
    const float dx = qx - u * ex, dy = qy - u * ey;
    best = min_f(best, dx * dx + dy * dy);
  }
  return best;
}

inline float light_law(const World& w, float ox, float oy, float ux, float uy, const float* src) {
  const float vx = src[0] - ox, vy = src[1] - oy;
  const float d2 = vx * vx + vy * vy;
  const float cos_phi = (ux * vx + uy * vy) / max_f(std::sqrt(d2), w.d_floor);
  return clip(max_f(cos_phi, 0.0f) / (1.0f + d2 / w.d0_sq), 0.0f, 1.0f);
}

// The 24 readings of a state (hcce.world.env.observe_noisy), noise given.
void observe(const World& w, const Sizes& z, const float* ef, const int32_t* ei,
             const float* noise, float* obs) {
  const int64_t n_pairs = 2 * z.trials;
  const int32_t pair = ei[kIpair];
  const int32_t cue = ei[kIcues + clamp_pair(pair, n_pairs)];
  const bool lamp_on = ei[kIk] < z.cue_steps;
  const bool in_reward = ei[kIphase] == kReward;
  const SinCos h = sincos_f(ef[kEheading]);
  // The rays side by side: every array below holds one value a sensor, and each loop over
  // the sensors has no branch, so the compiler computes the eight rays in one vector. Each
  // ray still meets the walls in their order with the same operations, so the same bits as
  // one ray at a time (the division, square root and selects are IEEE per lane); a native
  // closed-loop step spent ~7% of its time in the scalar ray cast.
  float ux[kSensors], uy[kSensors], ox[kSensors], oy[kSensors], best[kSensors], read[kObs];
  for (int i = 0; i < kSensors; ++i) {
    ux[i] = h.c * w.sensor_cos[i] - h.s * w.sensor_sin[i];
    uy[i] = h.s * w.sensor_cos[i] + h.c * w.sensor_sin[i];
    ox[i] = ef[kEx] + w.radius * ux[i];
    oy[i] = ef[kEy] + w.radius * uy[i];
    best[i] = INFINITY;  // hcce.world.sensors.ray_distances
  }
  for (int s = 0; s < w.n_walls; ++s) {
    const float ax = w.walls[s][0], ay = w.walls[s][1];
    const float ex = w.walls[s][2], ey = w.walls[s][3];
    for (int i = 0; i < kSensors; ++i) {
      const float wx = ax - ox[i], wy = ay - oy[i];
      const float denom = ux[i] * ey - uy[i] * ex;
      const bool parallel = std::fabs(denom) < 1e-12f;
      const float inv = 1.0f / (parallel ? 1.0f : denom);
      const float t = (wx * ey - wy * ex) * inv;
      const float u = (wx * uy[i] - wy * ux[i]) * inv;
      const bool hit = !parallel && t >= -1e-6f && u >= 0.0f && u <= 1.0f;
      best[i] = hit ? min_f(best[i], max_f(t, 0.0f)) : best[i];
    }
  }
  for (int i = 0; i < kSensors; ++i) read[i] = clip(1.0f - best[i] / w.distance_range, 0.0f, 1.0f);
  const int32_t side = ei[kIchoice] > 0 ? ei[kIchoice] : 0;
  const float* lamp = w.lamps[cue];  // the branch outside the loops: each loop a vector
  if (lamp_on)
    for (int i = 0; i < kSensors; ++i) read[8 + i] = light_law(w, ox[i], oy[i], ux[i], uy[i], lamp);
  else
    for (int i = 0; i < kSensors; ++i) read[8 + i] = 0.0f;
  const float* source = w.sources[side];
  if (in_reward)
    for (int i = 0; i < kSensors; ++i)
      read[16 + i] = light_law(w, ox[i], oy[i], ux[i], uy[i], source);
  else
    for (int i = 0; i < kSensors; ++i) read[16 + i] = 0.0f;
  const bool parked = ei[kIphase] == kParked || ei[kIdone] != 0;
  for (int i = 0; i < kObs; ++i) obs[i] = parked ? 0.0f : clip(read[i] + noise[i], 0.0f, 1.0f);
}

// Wheel speeds from the motor agent's E activations (hcce.neural.network.motor_from_activity).
void read_out(const Sizes& z, const float* readout, const float* acts, float lesioned,
              float* wheels) {
  const float keep = 1.0f - lesioned;
  const float v_max = readout[0];
  const float* weights = readout + 1;  // [2, motor_n]
  // Both wheels' sums in one loop, each in neuron order: two independent chains of adds
  // instead of one after the other (the same sums, so the same bits).
  float total[2] = {0.0f, 0.0f};
  for (int64_t i = 0; i < z.motor_n; ++i) {
    const float a = acts[z.motor_off + i] * keep;
    const float x = z.readout_push_pull ? v_max * a : 2.0f * a;
    for (int j = 0; j < 2; ++j) {
      const float p = x * weights[j * z.motor_n + i];
      total[j] = i == 0 ? p : total[j] + p;
    }
  }
  for (int j = 0; j < 2; ++j)
    wheels[j] = z.readout_push_pull ? total[j] : v_max * (total[j] - 1.0f);
}

// What the measures read of one step (hcce.world.env.step_noisy's info).
struct Info {
  int32_t pair, phase, cue_side, correct_side, choice, k;
  bool chose, rewarded, bump, pair_end;
  float reward, progress, x, y, heading;
};

// A step's record for traces (hcce.brain.rollout.TRACE_FIELDS), as floats: x, y, heading,
// bump, reward, phase, cue_side, correct_side, choice, pair, k, progress.
constexpr int kTrace = 12;
inline void write_trace(const Info& s, float* out) {
  const float values[kTrace] = {s.x, s.y, s.heading, s.bump ? 1.0f : 0.0f, s.reward,
                                static_cast<float>(s.phase), static_cast<float>(s.cue_side),
                                static_cast<float>(s.correct_side), static_cast<float>(s.choice),
                                static_cast<float>(s.pair), static_cast<float>(s.k), s.progress};
  std::memcpy(out, values, sizeof(values));
}

// One robot's world step (hcce.world.env.step_noisy): updates its env rows in place.
Info world_step(const World& w, const Sizes& z, const int32_t* schedule, const float* wheels,
                float* ef, int32_t* ei) {
  const int64_t n_pairs = 2 * z.trials;
  const int32_t pair = ei[kIpair];
  const int32_t cue = ei[kIcues + clamp_pair(pair, n_pairs)];
  const int32_t correct = correct_side(cue, schedule[clamp_pair(pair, n_pairs)]);
  const int32_t phase = ei[kIphase];
  const bool done = ei[kIdone] != 0;
  const float reward = phase == kReward ? 1.0f : 0.0f;
  const bool free = phase <= kResponse && ei[kIk] >= z.hold_steps && !done;

  // hcce.world.robot.clean_action and arc_move: the chord of the arc.
  float v_l = std::isnan(wheels[0]) ? 0.0f : wheels[0];
  float v_r = std::isnan(wheels[1]) ? 0.0f : wheels[1];
  v_l = clip(v_l, -w.v_max, w.v_max);
  v_r = clip(v_r, -w.v_max, w.v_max);
  const float v = 0.5f * (v_l + v_r);
  const float turn = (v_r - v_l) / w.wheel_base * w.dt;
  const float half = 0.5f * turn;
  const float sinc = half == 0.0f ? 1.0f : sincos_f(half).s / half;
  const float chord = v * w.dt * sinc;
  const SinCos mid = sincos_f(ef[kEheading] + half);
  const float nx = ef[kEx] + chord * mid.c, ny = ef[kEy] + chord * mid.s;
  float heading = ef[kEheading] + turn;  // wrapped to [-π, π) (hcce.world.robot.wrap_angle)
  {
    const float two_pi = 2.0f * kPi;
    const float a = heading + kPi;
    float m = std::fmod(a, two_pi);
    if (m != 0.0f && (m < 0.0f) != (two_pi < 0.0f)) m += two_pi;
    heading = m - kPi;
  }
  const bool bumped = min_wall_distance_sq(w, nx, ny) < w.radius * w.radius;
  const float px = free && !bumped ? nx : ef[kEx];
  const float py = free && !bumped ? ny : ef[kEy];
  heading = free ? heading : ef[kEheading];
  const bool bump = bumped && free;

  // Choice, progress (hcce.world.protocol.progress), reward count.
  const bool in_zone = py >= w.cross_y && std::fabs(px) >= w.zone_x;
  const bool chose = free && ei[kIchoice] == kNoChoice && in_zone;
  const int32_t choice = chose ? (px > 0.0f ? kRight : kLeft) : ei[kIchoice];
  const float y_start = ef[kEposes + 3 * clamp_pair(pair, n_pairs) + 1];
  const float stem = w.junction_y - y_start;
  const float along_stem = clip(py - y_start, 0.0f, stem);
  const float along_arm = py >= w.cross_y ? min_f(std::fabs(px), w.zone_x) : 0.0f;
  const float here = clip((along_stem + along_arm) / (stem + w.zone_x), 0.0f, 1.0f);
  const float progress = chose ? 1.0f : max_f(ef[kEprogress], here);
  const int32_t reward_count = ei[kIrc] + (phase == kReward ? 1 : 0);

  const Info info{pair, phase, cue, correct, choice, ei[kIk], chose,
                  is_correct(choice, correct), bump, false, reward, progress, px, py, heading};
  Info out = info;
  if (done) return out;  // the state stays frozen once the lifetime is over

  const int32_t t = ei[kIt] + 1, k = ei[kIk] + 1;
  const bool pair_end = k == z.pair_steps;
  out.pair_end = pair_end;
  const bool done_now = t >= z.lifetime_steps;
  const int32_t new_pair = pair + (pair_end ? 1 : 0);
  const float* start = ef + kEposes + 3 * clamp_pair(new_pair, n_pairs);
  const bool replace = pair_end && !done_now;
  ef[kEx] = replace ? start[0] : px;
  ef[kEy] = replace ? start[1] : py;
  ef[kEheading] = replace ? start[2] : heading;
  ef[kEprogress] = pair_end ? 0.0f : progress;
  ei[kIt] = t;
  ei[kIpair] = new_pair;
  ei[kIk] = pair_end ? 0 : k;
  ei[kIchoice] = pair_end ? kNoChoice : choice;
  ei[kIrc] = pair_end ? 0 : reward_count;
  ei[kIbumps] += bump ? 1 : 0;
  ei[kIbump] = bump ? 1 : 0;
  ei[kIdone] = done_now ? 1 : 0;
  const int32_t new_cue = ei[kIcues + clamp_pair(new_pair, n_pairs)];
  const int32_t new_correct = correct_side(new_cue, schedule[clamp_pair(new_pair, n_pairs)]);
  // hcce.world.protocol.phase_of
  int32_t new_phase;
  if (ei[kIchoice] != kNoChoice)
    new_phase = is_correct(ei[kIchoice], new_correct) && ei[kIrc] < z.reward_steps ? kReward
                                                                                   : kParked;
  else
    new_phase = ei[kIk] < z.cue_steps ? kSample : ef[kEy] < w.cross_y ? kDelay : kResponse;
  if (done_now) new_phase = kParked;
  ei[kIphase] = new_phase;
  ei[kIcue] = new_cue;
  ei[kIcorrect] = new_correct;
  ef[kEreward] = new_phase == kReward ? 1.0f : 0.0f;
  return out;
}

// The measures' accumulators of one robot (hcce.brain.measures.Acc), packed:
//   float: lean_sum, pair_reward[P], pair_progress[P], wm sums[2][n], c sums[2][n],
//          c buffer[n], r sums[2][n];
//   int:   bumps, lean_steps, pair_choice[P], pair_rewarded[P], pair_cue_side[P],
//          pair_correct_side[P], wm counts[2], c counts[2], c buffer count, r counts[2].
void add_pattern(float* sums, int32_t* counts, int32_t side, bool on, const float* a, int64_t n,
                 int32_t count) {
  if (!on || side < 0 || side > 1) return;
  for (int64_t i = 0; i < n; ++i) sums[side * n + i] += a[i];
  counts[side] += count;
}

void measure(const Sizes& z, float arm_reach, const Info& s, const float* acts, float* af,
             int32_t* ai) {
  const int64_t P = 2 * z.trials;
  const bool valid = s.pair < P;
  const bool sided = s.choice == kLeft || s.choice == kRight;
  const int32_t side = s.correct_side == kBoth ? s.cue_side : s.correct_side;
  const float sign = side == kRight ? 1.0f : side == kLeft ? -1.0f : 0.0f;
  const bool before = valid && s.phase != kReward && s.phase != kParked && sign != 0.0f;
  if (before) {
    // x / arm_reach as XLA:CPU evaluates a division by a constant: times its reciprocal.
    af[0] = af[0] + sign * s.x * (1.0f / arm_reach);
    ai[1] += 1;
  }
  if (s.bump && valid) ai[0] += 1;
  if (valid) {
    af[1 + s.pair] = af[1 + s.pair] + s.reward;
    af[1 + P + s.pair] = max_f(af[1 + P + s.pair], s.progress);
    ai[2 + s.pair] = s.choice;
    ai[2 + P + s.pair] = s.rewarded ? 1 : 0;
    ai[2 + 2 * P + s.pair] = s.cue_side;
    ai[2 + 3 * P + s.pair] = s.correct_side;
  }
  float* f = af + 1 + 2 * P;
  int32_t* c = ai + 2 + 4 * P;
  if (z.wm_n) {  // eq. (4): cue side, delay and response steps
    add_pattern(f, c, s.cue_side, valid && (s.phase == kDelay || s.phase == kResponse),
                acts + z.wm_off, z.wm_n, 1);
    f += 2 * z.wm_n;
    c += 2;
  }
  if (z.c_n) {  // eq. (5): response steps, assigned to the side chosen at the choice
    float* buffer = f + 2 * z.c_n;
    int32_t* count = c + 2;
    const float* a = acts + z.c_off;
    if (valid && s.phase == kResponse) {
      for (int64_t i = 0; i < z.c_n; ++i) buffer[i] += a[i];
      *count += 1;
    }
    const bool chose = valid && s.chose && sided;
    add_pattern(f, c, s.choice, chose, buffer, z.c_n, *count);
    if (chose || s.pair_end) {
      for (int64_t i = 0; i < z.c_n; ++i) buffer[i] = 0.0f;
      *count = 0;
    }
    f += 3 * z.c_n;
    c += 3;
  }
  if (z.r_n)  // eq. (6): the arm the reward is received in, reward steps
    add_pattern(f, c, s.choice, valid && s.phase == kReward && sided, acts + z.r_off, z.r_n, 1);
}

// The constants of a call, parsed and checked once (nullptr: fine; else what is wrong).
struct Constants {
  World w;
  Sizes z;
  const float* readout;
};

inline const char* parse(const float* world, int64_t n_world, const int64_t* sizes,
                         int64_t n_sizes, const float* readout, int64_t n_readout, Constants& c) {
  if (n_sizes != static_cast<int64_t>(sizeof(Sizes) / sizeof(int64_t)))
    return "sizes has the wrong length";
  std::memcpy(&c.z, sizes, sizeof(Sizes));
  const int64_t n_walls = n_world >= kWorldHead ? static_cast<int64_t>(world[kWorldHead - 1]) : -1;
  if (n_walls < 0 || n_walls > 8 || n_world != kWorldHead + 5 * n_walls)
    return "world constants do not hold 0 to 8 walls";
  World& w = c.w;
  const float* q = world;
  w.radius = q[0], w.wheel_base = q[1], w.v_max = q[2], w.dt = q[3], w.distance_range = q[4];
  w.d0_sq = q[5], w.d_floor = q[6], w.cross_y = q[7], w.zone_x = q[8], w.junction_y = q[9];
  w.arm_reach = q[10];
  std::memcpy(w.lamps, q + 11, sizeof(w.lamps));
  std::memcpy(w.sources, q + 15, sizeof(w.sources));
  std::memcpy(w.sensor_cos, q + 19, sizeof(w.sensor_cos));
  std::memcpy(w.sensor_sin, q + 27, sizeof(w.sensor_sin));
  w.n_walls = static_cast<int>(n_walls);
  std::memcpy(w.walls, q + kWorldHead, sizeof(float) * 5 * n_walls);
  if (n_readout != 1 + 2 * c.z.motor_n) return "readout weights do not match the motor";
  c.readout = readout;
  return nullptr;
}

// One robot's step after its brain's: read-out, world step, measures, next observation
// (and the step's record for traces where `trace` is not null).
inline void robot_step(const Constants& c, const float* acts, float lesioned,
                       const int32_t* schedule, const float* noise, float* ef, int32_t* ei,
                       float* af, int32_t* ai, float* obs, float* trace) {
  float wheels[2];
  read_out(c.z, c.readout, acts, lesioned, wheels);
  const Info info = world_step(c.w, c.z, schedule, wheels, ef, ei);
  measure(c.z, c.w.arm_reach, info, acts, af, ai);
  observe(c.w, c.z, ef, ei, noise, obs);
  if (trace) write_trace(info, trace);
}

}  // namespace
}  // namespace hcce_env
