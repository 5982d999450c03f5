// hcce native CPU kernel: one synchronous network step with plasticity (docs/model.md
// §3.1-§3.2) for B assemblies, one group of V assemblies at a time per thread, each target
// row's *live* synapses only.
//
// The rows of an agent (E targets, then I targets) come in tiles of V rows (V = 4, 8 or 16,
// a runtime attribute), one row per SIMD lane, so the drive, the activation and the rule's
// per-row coefficients are vectors over rows. For every tile and synapse set (afferent, E, I)
// slot k of lane l is row l's k-th live synapse of the set (ascending columns); the kernel
// reads the first `count` slots, count = the largest live count of the tile's rows. A shorter
// row's extra slots hold absent synapses (C = 0): they add nothing to the drive, and their
// weights, which learn like any other, are never read (an absent synapse cannot change an
// activation). Per assembly b every buffer is a contiguous slice [b][item]:
//   consts : the C values (sign * gain * mask / count) of the slots read, packed tile by tile,
//            set by set, [count][V] each, then the slots not read; then per agent per set 9
//            values (eta, c0..c4, s0..s2) and per population alpha, beta, theta (at c_off);
//   cols   : int16, the same packed slots: which presynaptic index each reads;
//   counts : int32 [n_tiles][3], count per tile and set;
//   weights: W in the same packed slots, updated in place;
//   acts   : per agent a_E then a_I, each padded to whole tiles;
//   sensors: the readings; lesion: one value per agent (1 = silenced).
//   modes  : int32 per agent, 1 where the assembly's group takes the group path (below).
//   rows   : int16, per position of acts, the agent's row that lane computes in the tile path.
// The tile path takes an agent's E rows, and its I rows, in the order of their live counts
// (descending, per assembly), so that rows with similar counts share a tile and fewer padded
// slots are read: lane l of tile t computes row rows[t V + l]; acts stay in row order.
// hcce.neural.native.step builds these buffers (and documents the packing).
//
// Group path. Assemblies come in groups of V consecutive ones (the threads take whole
// groups). Where V assemblies share an agent's connectivity closely, as an evolution's batch
// does (frozen species, and sorted coverage rows that differ from the best assembly in one
// species), the group takes that agent with one assembly per lane instead:
// row by row, each row's slots the union of the lanes' live synapses (per set, ascending
// columns), the presynaptic values one vector load each. A row's drive then sums the same
// non-zero terms in the same order as the tile path (absent synapses add exact zeros) and the
// rule is the same expression, so both paths give the same numbers bit for bit (tested).
// In a closed loop (HcceClosedLoop: a group's whole lifetime in one call) the group path does
// each step's plasticity in the next step's drive pass, walking the slots once a step; the
// same operations on the same values as a step alone (HcceBrainStep), which learns at its end.
//
// A row's columns are the agent's afferent terminals (links concatenated), then its E, then
// its I neurons. With y fixed per row every term of the rule's coefficient form
// (hcce.neural.rules) is affine in x except the covariance tanh:
//   F = aF x + bF + s0 tanh(4 (1 - |x - y|) - 2),  A = c0 y x + F+,  B = aB x + bB - |F|,
//   w <- clip(w + eta (A + w B), 0, 1).
// A set's rule is the same for all rows of a tile, so the tanh is computed only for the
// covariance rule, F only for the rules that have it, and a set with eta = 0 is skipped.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include <immintrin.h>

#include "env_world.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

constexpr int kAgentMeta = 8;   // n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links
constexpr int kSetParams = 9;

namespace {

struct Agent {
  int64_t n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links;
  int64_t out_off, tile_off;  // derived: its E outputs in `outputs`, its first tile in counts
};

struct Assembly {
  const float* consts;
  const int16_t* cols;
  const int32_t* counts;
  float* weights;
  float* acts;
  const float* sensors;
  const float* lesion;
  const int32_t* modes;  // per agent: 1 = its group takes the group path
  const int16_t* rows;   // per act position of the tile path: the row it computes (below)
};

struct Scratch {
  std::vector<float> outputs, pre, xs, tile_vecs;  // tile_vecs: a vector per tile or row
  std::vector<int32_t> counts;
};

// Where one group-path agent's step keeps what its plasticity reads: the presynaptic values
// its drive read (xs, [n_pre][V]) and its rows' new activations (hs, V floats per row). A
// step alone keeps them in Scratch and learns at its end (learn). A closed loop keeps them in
// its Lifetime from step to step and does each step's plasticity in the next step's drive
// pass (pending: hs holds the step before's activations, prev its presynaptic values, while
// xs takes this step's), so the slots are walked once a step instead of twice.
struct Carry {
  float* xs;
  const float* prev;
  float* hs;
  bool pending, learn;
};

// A closed loop's Carry buffers for one group of V assemblies, per agent: the presynaptic
// values of two steps (pre[cur]: this step's) and hs. The group path's per-agent rules
// (Kernel<V>::GroupRules: the lanes' parameters as vectors, the rows' counts) do not change
// in a lifetime: made at the group's first step and kept (rules_ready), where a step alone
// makes them again each step.
struct alignas(64) Block {
  unsigned char bytes[64];
};
struct Lifetime {
  std::vector<float> pre[2], hs;
  std::vector<int64_t> pre_off, hs_off, counts_off;
  std::vector<Block> rules;
  std::vector<int32_t> counts;
  int cur = 0;
  bool pending = false, rules_ready = false;
};

// The kernel for tiles of V rows (V = 4, 8 or 16 floats per vector; the build's native width
// is the fast one, the others exist for tests and benchmarks).
typedef float vf4 __attribute__((vector_size(16)));
typedef float vf8 __attribute__((vector_size(32)));
typedef float vf16 __attribute__((vector_size(64)));
typedef int32_t vi4 __attribute__((vector_size(16)));
typedef int32_t vi8 __attribute__((vector_size(32)));
typedef int32_t vi16 __attribute__((vector_size(64)));
template <int V>
struct Vectors;
template <>
struct Vectors<4> {
  using f = vf4;
  using i = vi4;
};
template <>
struct Vectors<8> {
  using f = vf8;
  using i = vi8;
};
template <>
struct Vectors<16> {
  using f = vf16;
  using i = vi16;
};

template <int V>
struct Kernel {
  using vf = typename Vectors<V>::f;
  using vi = typename Vectors<V>::i;

  static inline vf splat(float v) { return vf{} + v; }
  static inline vf vec(float v) { return splat(v); }  // a parameter as a vector over lanes
  static inline vf vec(vf v) { return v; }
  // max and min as x86 defines them (a > b ? a : b, a < b ? a : b), by instruction: without
  // -ffinite-math-only the compiler writes the ternary as a compare and a blend.
  static inline vf vmax(vf a, vf b) {
#if defined(__AVX2__)
    if constexpr (V == 4) return (vf)_mm_max_ps((__m128)a, (__m128)b);
    if constexpr (V == 8) return (vf)_mm256_max_ps((__m256)a, (__m256)b);
#if defined(__AVX512F__)
    if constexpr (V == 16) return (vf)_mm512_max_ps((__m512)a, (__m512)b);
#else
    if constexpr (V == 16)
      return join(_mm256_max_ps(half<0>(a), half<0>(b)), _mm256_max_ps(half<1>(a), half<1>(b)));
#endif
#endif
    return a > b ? a : b;
  }
  static inline vf vmin(vf a, vf b) {
#if defined(__AVX2__)
    if constexpr (V == 4) return (vf)_mm_min_ps((__m128)a, (__m128)b);
    if constexpr (V == 8) return (vf)_mm256_min_ps((__m256)a, (__m256)b);
#if defined(__AVX512F__)
    if constexpr (V == 16) return (vf)_mm512_min_ps((__m512)a, (__m512)b);
#else
    if constexpr (V == 16)
      return join(_mm256_min_ps(half<0>(a), half<0>(b)), _mm256_min_ps(half<1>(a), half<1>(b)));
#endif
#endif
    return a < b ? a : b;
  }
  static inline vf vabs(vf a) {  // clears the sign bit: exact
    vi bits;
    std::memcpy(&bits, &a, sizeof(vf));
    bits &= 0x7fffffff;
    std::memcpy(&a, &bits, sizeof(vf));
    return a;
  }
  // a * b + c rounded once. The build turns off FP contraction (-ffp-contract=off), so every
  // FMA of the kernel is this one, written where it is meant, and every build computes the
  // same operations. The instructions by width (a loop of fmaf over lanes computes the same
  // but went through the stack: 40% slower).
  static inline vf fma(vf a, vf b, vf c) {
#if defined(__FMA__)
    if constexpr (V == 4) return (vf)_mm_fmadd_ps((__m128)a, (__m128)b, (__m128)c);
    if constexpr (V == 8) return (vf)_mm256_fmadd_ps((__m256)a, (__m256)b, (__m256)c);
#if defined(__AVX512F__)
    if constexpr (V == 16) return (vf)_mm512_fmadd_ps((__m512)a, (__m512)b, (__m512)c);
#else
    if constexpr (V == 16)  // two 256-bit halves
      return join(_mm256_fmadd_ps(half<0>(a), half<0>(b), half<0>(c)),
                  _mm256_fmadd_ps(half<1>(a), half<1>(b), half<1>(c)));
#endif
#endif
    vf r;  // elsewhere (AArch64) the compiler's own vector FMA
    for (int l = 0; l < V; ++l) r[l] = __builtin_fmaf(a[l], b[l], c[l]);
    return r;
  }
  // 16 lanes on 256-bit hardware: the halves of a vector, and two halves joined.
  template <int H>
  static inline __m256 half(vf16 v) {
    return (__m256)__builtin_shufflevector(v, v, 8 * H, 8 * H + 1, 8 * H + 2, 8 * H + 3,
                                           8 * H + 4, 8 * H + 5, 8 * H + 6, 8 * H + 7);
  }
  static inline vf16 join(__m256 lo, __m256 hi) {
    return __builtin_shufflevector((vf8)lo, (vf8)hi, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12,
                                   13, 14, 15);
  }
  static inline vf load(const float* p) {
    vf v;
    std::memcpy(&v, p, sizeof(vf));
    return v;
  }
  static inline void store(float* p, vf v) { std::memcpy(p, &v, sizeof(vf)); }
  // The presynaptic values of one vector slot, by the hardware gather instruction (kHw, in
  // AVX-512 builds only) or by scalar loads; the same values either way. Which is faster
  // depends on the core, not the ISA level: the gather was 7% faster on an AVX-512 Xeon
  // (docs/performance.md, 2026-12-17, 0efba3d), slower on every AMD core measured (Zen 1,
  // 2026-12-13; Zen 3, 0.89x, 2026-12-24; Zen 5, AVX-512, the tile path ~1.3x slower,
  // 2026-12-25). So the call says which (the `gather` attribute, chosen per host).
#if defined(__AVX512F__)
  static constexpr bool kHasHardwareGather = true;
#else
  static constexpr bool kHasHardwareGather = false;
#endif
  template <bool kHw>
  static inline vf gather(const float* base, const int16_t* idx) {
#if defined(__AVX512F__)
    if constexpr (kHw && V == 8) {
      const __m256i i = _mm256_cvtepi16_epi32(_mm_loadu_si128((const __m128i*)idx));
      const __m256 g = _mm256_i32gather_ps(base, i, 4);
      return load(reinterpret_cast<const float*>(&g));
    }
    if constexpr (kHw && V == 16) {
      const __m512i i = _mm512_cvtepi16_epi32(_mm256_loadu_si256((const __m256i*)idx));
      const __m512 g = _mm512_i32gather_ps(i, base, 4);
      return load(reinterpret_cast<const float*>(&g));
    }
#endif
    // The indices four at a time, one 64-bit load each split in registers: the forward pass
    // is bound by its loads on Zen 1, and this leaves 12 of a vector slot's 18 (8 indices,
    // 8 values, the constant and the weight)
    // (kernel alone, one thread, B = 16: 4.15 -> 3.79 us an assembly-step without learning;
    // docs/performance.md, 2026-12-22). The same values.
    static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "index words are split low first");
    vf v;
    for (int q = 0; q < V / 4; ++q) {
      uint64_t word;
      std::memcpy(&word, idx + 4 * q, sizeof(word));
      for (int l = 0; l < 4; ++l)
        v[4 * q + l] = base[static_cast<int16_t>(static_cast<uint16_t>(word >> (16 * l)))];
    }
    return v;
  }

  // tanh by its (7, 6) Pade approximant: error < 2e-7 in float32 on [-2, 2], the whole range of
  // the covariance rule's argument for x, y in [0, 1]; a rational function vectorises.
  static inline vf tanh_pade(vf z) {
    const vf z2 = z * z;
    const vf num = fma(z2, fma(z2, z2 + 378.0f, splat(17325.0f)), splat(135135.0f));
    const vf den = fma(z2, fma(z2, fma(z2, splat(28.0f), splat(3150.0f)), splat(62370.0f)),
                       splat(135135.0f));
    return z * num / den;
  }

  // exp for the sigmoid, vectorised: 2^n * p(r) with n = round(z / ln 2), r = z - n ln 2 (ln 2
  // split in two for exactness) and p a degree-6 Taylor polynomial; relative error ~2e-7 over
  // the clamped range, where a call to expf per lane would not vectorise.
  static inline vf vfloor(vf x) {
    const vf t = __builtin_convertvector(__builtin_convertvector(x, vi), vf);  // trunc
    return t > x ? t - 1.0f : t;
  }

  static inline vf vexp(vf z) {
    z = vmin(vmax(z, splat(-87.0f)), splat(88.0f));
    const vf n = vfloor(fma(z, splat(1.44269504f), splat(0.5f)));
    const vf r = fma(-n, splat(1.42860677e-6f), fma(-n, splat(0.693145752f), z));
    vf p = splat(1.0f / 720.0f);
    p = fma(p, r, splat(1.0f / 120.0f));
    p = fma(p, r, splat(1.0f / 24.0f));
    p = fma(p, r, splat(1.0f / 6.0f));
    p = fma(p, r, splat(0.5f));
    p = fma(p, r, splat(1.0f));
    p = fma(p, r, splat(1.0f));
    const vi bits = (__builtin_convertvector(n, vi) + 127) << 23;
    vf scale;
    std::memcpy(&scale, &bits, sizeof(vf));
    return p * scale;
  }

  // The rule's per-row coefficients (lanes: rows of one assembly in a tile, or one row of V
  // assemblies in a group): every term of the coefficient form is affine in x but the tanh.
  struct Rule {
    vf eta, s0, a_f, b_f, a_a, a_b, b_b;
  };
  // P = float (the tile path: one assembly, scalars broadcast) or vf (the group path: one
  // value per lane); the same expression either way, so the same numbers.
  template <class P>
  static inline Rule rule(const P* sp, vf y) {  // sp: eta, c0..c4, s0..s2
    const vf two_y_m1 = fma(splat(2.0f), y, splat(-1.0f));
    const vf c7 = vec(sp[7]), c8 = vec(sp[8]);
    return Rule{vec(sp[0]),
                vec(sp[6]),
                fma(c7 * y, two_y_m1, (c8 + c8) * two_y_m1),
                -c8 * two_y_m1,
                vec(sp[1]) * y,
                fma(vec(sp[2]), y, vec(sp[4])),
                fma(vec(sp[3]), y, vec(sp[5]) * y * y)};
  }

  // The covariance rule's tanh of a synapse's presynaptic x and postsynaptic y.
  static inline vf covariance_tanh(vf x, vf y) {
    return tanh_pade(fma(splat(-4.0f), vabs(x - y), splat(2.0f)));
  }

  // One synapse's update: kF, the rule has a soft-bounded term F (rules 4, 7, 9; the others
  // skip it exactly: F = 0); kTanh, that term is the covariance tanh (rule 4).
  // The coefficients are taken by value: a Rule in memory would be reloaded after every
  // store through a float pointer (it might alias), one load per coefficient and slot.
  // kTanh: t is covariance_tanh(x, y), computed apart (with_tanh).
  template <bool kF, bool kTanh>
  static inline vf learn_one(vf eta, vf s0, vf a_f, vf b_f, vf a_a, vf a_b, vf b_b, vf x,
                             vf w_old, vf t) {
    vf dw;
    if (kF) {
      vf f = fma(a_f, x, b_f);
      if (kTanh) f = fma(s0, t, f);
      dw = fma(w_old, fma(a_b, x, b_b) - vabs(f), fma(a_a, x, vmax(f, splat(0.0f))));
    } else {
      dw = fma(w_old, fma(a_b, x, b_b), a_a * x);
    }
    return vmin(vmax(fma(eta, dw, w_old), splat(0.0f)), splat(1.0f));
  }

  // body(k, t) for the slots k < n of a set, t the covariance tanh of slot k's x(k) and the
  // row's y where kTanh. The tanh is a chain of ~40 cycles (a division at its end) on which
  // the update waits: computed first for a block of slots, the blocks' chains overlap each
  // other and the updates instead of filling the scheduler one slot at a time (a real
  // stage-2 epoch, native env: 1.03x). The same operations on the same values.
  static constexpr int64_t kTanhBlock = 32;
  template <bool kTanh, class X, class Body>
  static inline void with_tanh(int64_t n, vf y, X x, Body body) {
    if constexpr (kTanh) {
      alignas(64) float ts[kTanhBlock * V];
      for (int64_t k0 = 0; k0 < n; k0 += kTanhBlock) {
        const int64_t m = std::min(kTanhBlock, n - k0);
        for (int64_t k = 0; k < m; ++k) store(ts + k * V, covariance_tanh(x(k0 + k), y));
        for (int64_t k = 0; k < m; ++k) body(k0 + k, load(ts + k * V));
      }
    } else {
      for (int64_t k = 0; k < n; ++k) body(k, vf{});
    }
  }

  // Tile path: plasticity of one set's first n slots (x from the gathered copy xs).
  template <bool kF, bool kTanh>
  static inline void learn_tile(const Rule& r, vf y, const float* xs, float* w, int64_t n) {
    const vf eta = r.eta, s0 = r.s0, a_f = r.a_f, b_f = r.b_f, a_a = r.a_a, a_b = r.a_b;
    const vf b_b = r.b_b;
    auto x = [xs](int64_t k) { return load(xs + k * V); };
    with_tanh<kTanh>(n, y, x, [=](int64_t k, vf t) {
      store(w + k * V, learn_one<kF, kTanh>(eta, s0, a_f, b_f, a_a, a_b, b_b, x(k),
                                            load(w + k * V), t));
    });
  }

  // Group path: n vector slots, x read straight from the lane-minor presynaptic vector.
  template <bool kF, bool kTanh>
  static inline void learn_group(const Rule& r, vf y, const float* pre_t, const int16_t* col,
                                 float* w, int64_t n) {
    const vf eta = r.eta, s0 = r.s0, a_f = r.a_f, b_f = r.b_f, a_a = r.a_a, a_b = r.a_b;
    const vf b_b = r.b_b;
    auto x = [pre_t, col](int64_t k) { return load(pre_t + col[k * V] * V); };
    with_tanh<kTanh>(n, y, x, [=](int64_t k, vf t) {
      store(w + k * V, learn_one<kF, kTanh>(eta, s0, a_f, b_f, a_a, a_b, b_b, x(k),
                                            load(w + k * V), t));
    });
  }

  // The selectors (s0, s1, s2) of a set pick the cheapest exact update.
  static inline int rule_kind(float s0, float s1, float s2) {
    return s0 != 0.0f ? 2 : (s1 != 0.0f || s2 != 0.0f) ? 1 : 0;
  }

  // Every link source's outputs at t: agents' E activations (0 if silenced), then sensors.
  static void outputs_of(const Assembly& g, const std::vector<Agent>& agents, int64_t n_sensors,
                         float* outputs) {
    int64_t out = 0;
    for (size_t a = 0; a < agents.size(); ++a) {
      const float keep = 1.0f - g.lesion[a];
      for (int64_t k = 0; k < agents[a].n_e; ++k, ++out)
        outputs[out] = g.acts[agents[a].act_off + k] * keep;
    }
    std::memcpy(outputs + out, g.sensors, sizeof(float) * n_sensors);
  }

  // Agent ag's presynaptic vector at t (links, own E outputs, own I), block by block:
  // copy(j, from, off, n) puts n values at presynaptic indices j..j+n, taken at `off` of the
  // link sources' outputs (from = 0) or of the agent's own I activations (from = 1).
  template <class Copy>
  static inline void presynaptic(const Agent& ag, ffi::Span<const int64_t> link_meta, Copy copy) {
    int64_t j = 0;
    for (int64_t k = 0; k < ag.n_links; ++k) {
      const int64_t off = link_meta[2 * (ag.link_start + k)];
      const int64_t size = link_meta[2 * (ag.link_start + k) + 1];
      copy(j, 0, off, size);
      j += size;
    }
    copy(j, 0, ag.out_off, ag.n_e);
    copy(j + ag.n_e, 1, 0, ag.n_i);
  }
  // Where an assembly's own I activations of agent ag start (after its E rows' whole tiles).
  static inline const float* own_i(const Assembly& g, const Agent& ag) {
    return g.acts + ag.act_off + (ag.n_e + V - 1) / V * V;
  }

  // n values of V sources, lane-minor: dst[q V + l] = src[l][q]. With 8 lanes on AVX, eight
  // values of eight lanes at a time by an 8 x 8 transpose in registers instead of 64 scalar
  // loads and stores (the same values; the group path's kernel alone on a real stage-2
  // epoch's assemblies, B = 16, one thread: 1.04-1.05x, docs/performance.md, 2026-12-22).
  static inline void transpose_copy(const float* const* src, int64_t n, float* dst) {
    int64_t q = 0;
#if defined(__AVX2__)
    if constexpr (V == 8) {
      for (; q + 8 <= n; q += 8) {
        __m256 r[8];
        for (int l = 0; l < 8; ++l) r[l] = _mm256_loadu_ps(src[l] + q);
        const __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpackhi_ps(r[0], r[1]);
        const __m256 t2 = _mm256_unpacklo_ps(r[2], r[3]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
        const __m256 t4 = _mm256_unpacklo_ps(r[4], r[5]), t5 = _mm256_unpackhi_ps(r[4], r[5]);
        const __m256 t6 = _mm256_unpacklo_ps(r[6], r[7]), t7 = _mm256_unpackhi_ps(r[6], r[7]);
        const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
        const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
        const __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
        const __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
        // Column i of the 8 x 8 block: value q + i of every lane.
        float* d = dst + q * 8;
        _mm256_storeu_ps(d, _mm256_permute2f128_ps(u0, u4, 0x20));
        _mm256_storeu_ps(d + 8, _mm256_permute2f128_ps(u1, u5, 0x20));
        _mm256_storeu_ps(d + 16, _mm256_permute2f128_ps(u2, u6, 0x20));
        _mm256_storeu_ps(d + 24, _mm256_permute2f128_ps(u3, u7, 0x20));
        _mm256_storeu_ps(d + 32, _mm256_permute2f128_ps(u0, u4, 0x31));
        _mm256_storeu_ps(d + 40, _mm256_permute2f128_ps(u1, u5, 0x31));
        _mm256_storeu_ps(d + 48, _mm256_permute2f128_ps(u2, u6, 0x31));
        _mm256_storeu_ps(d + 56, _mm256_permute2f128_ps(u3, u7, 0x31));
      }
    }
#endif
    for (; q < n; ++q)
      for (int l = 0; l < V; ++l) dst[q * V + l] = src[l][q];
  }

  // Tile path: one agent of one assembly, its rows in tiles of V (one row per lane), in three
  // passes over the tiles: drives, activations, plasticity. A tile's activation is a long
  // dependent chain (the sigmoid's exp and division) that its own plasticity waits for; done
  // tile after tile the chains overlap one another instead of stalling each tile's update
  // (measured: docs/performance.md, 2026-12-17, 8df3bec). The same operations on the same values.
  template <bool kHw>
  static void agent_tiles(const Assembly& g, const Agent& ag, const float* outputs,
                          ffi::Span<const int64_t> link_meta, bool learn, Scratch& s) {
    float* pre = s.pre.data();
    float* xs = s.xs.data();  // the gathered presynaptic values, at the slots' packed offsets
    float* hs = s.tile_vecs.data();  // per tile: its drive, then its activation (V floats)
    // Presynaptic vector at t, copied before this agent's activations are overwritten.
    presynaptic(ag, link_meta, [&](int64_t j, int from, int64_t off, int64_t n) {
      std::memcpy(pre + j, (from == 0 ? outputs : own_i(g, ag)) + off, sizeof(float) * n);
    });
    const int64_t tiles_e = (ag.n_e + V - 1) / V, tiles = tiles_e + (ag.n_i + V - 1) / V;
    const float* set_par = g.consts + ag.c_off;
    const float* pop_par = set_par + 6 * kSetParams;
    const int32_t* counts = g.counts + 3 * ag.tile_off;
    int64_t slot = ag.w_off;  // start of the next tile's slots in consts, cols, weights
    for (int64_t t = 0; t < tiles; ++t) {
      // The tile's three sets lie one after the other: one loop over all their slots sums
      // the same terms in the same order as a loop per set, with one loop exit (a branch
      // the core mispredicts) a tile instead of three (on Zen 1: kernel alone, B = 16,
      // 7.4 -> 6.8 us an assembly-step; docs/performance.md, 2026-12-22).
      const int64_t n = counts[3 * t] + counts[3 * t + 1] + counts[3 * t + 2];
      const float* c = g.consts + slot;
      const float* w = g.weights + slot;
      const int16_t* col = g.cols + slot;
      float* x_out = xs + (slot - ag.w_off);
      vf h = {};
      for (int64_t k = 0; k < n; ++k) {
        const vf x = gather<kHw>(pre, col + k * V);
        store(x_out + k * V, x);
        h = fma(load(c + k * V) * load(w + k * V), x, h);
      }
      slot += n * V;
      store(hs + t * V, h);
    }
    float* act = g.acts + ag.act_off;
    for (int64_t t = 0; t < tiles; ++t) {
      const int tgt = t < tiles_e ? 0 : 1;
      const vf alpha = splat(pop_par[tgt * 3]), beta = splat(pop_par[tgt * 3 + 1]);
      const vf theta = splat(pop_par[tgt * 3 + 2]);
      const vf target = 1.0f / (1.0f + vexp(-beta * (load(hs + t * V) - theta)));
      // This tile's rows (a permutation of the agent's rows): their activations at t, then
      // at t + 1 in place (the presynaptic values were copied above).
      const int16_t* row = g.rows + ag.act_off + t * V;
      const vf a_old = gather<kHw>(act, row);
      const vf y = fma(alpha, target - a_old, a_old);
      for (int l = 0; l < V; ++l) act[row[l]] = y[l];
      store(hs + t * V, y);
    }
    if (!learn) return;
    slot = ag.w_off;
    for (int64_t t = 0; t < tiles; ++t) {
      const int tgt = t < tiles_e ? 0 : 1;
      for (int set = 0; set < 3; ++set) {
        const int64_t n = counts[3 * t + set];
        const float* sp = set_par + (tgt * 3 + set) * kSetParams;
        const int64_t at = slot;
        slot += n * V;
        if (n == 0 || sp[0] == 0.0f) continue;
        const vf y = load(hs + t * V);
        const Rule r = rule(sp, y);
        float* w = g.weights + at;
        const float* x = xs + (at - ag.w_off);
        switch (rule_kind(sp[6], sp[7], sp[8])) {
          case 2: learn_tile<true, true>(r, y, x, w, n); break;
          case 1: learn_tile<true, false>(r, y, x, w, n); break;
          default: learn_tile<false, false>(r, y, x, w, n);
        }
      }
    }
  }

  // Group path: one agent of V assemblies that share its connectivity closely (one assembly
  // per lane), each row's slots the union of the lanes' live synapses, in ascending columns
  // set by set (the tile path's order: the drive sums the same terms in the same order, the
  // absent ones adding exact zeros). The group's V regions of the agent, lane 0's first,
  // form one lane-minor buffer: vector slot u is in lane (u / per_lane)'s region; a Cursor
  // walks it in order, without divisions.
  struct Cursor {
    const Assembly* lanes;
    int64_t w_off, per_lane, lane = 0, off = 0;  // off: vector slots into lane's region
    // body(consts, cols, weights, n) over the next n slots, in runs within one region.
    template <class Body>
    inline void run(int64_t n, Body&& body) {
      while (n > 0) {
        if (off == per_lane) ++lane, off = 0;
        const int64_t len = std::min(n, per_lane - off), at = w_off + off * V;
        body(lanes[lane].consts + at, lanes[lane].cols + at, lanes[lane].weights + at, len);
        off += len;
        n -= len;
      }
    }
    // body(consts, cols, weights) at the next n slots where they lie in one region (then
    // true, and the cursor moves past them); false (and nothing done) where they do not.
    template <class Body>
    inline bool run_within(int64_t n, Body&& body) {
      if (n <= 0) return false;
      if (off == per_lane) ++lane, off = 0;
      if (off + n > per_lane) return false;
      const int64_t at = w_off + off * V;
      body(lanes[lane].consts + at, lanes[lane].cols + at, lanes[lane].weights + at);
      off += n;
      return true;
    }
  };

  // A group's per-row slot counts and the lanes' rule and population parameters as vectors,
  // for one agent (read once per step).
  struct GroupRules {
    vf pop[2][3], sp[2][3][kSetParams];
    int kind[2][3] = {};
    bool any[2][3] = {};
    const int32_t* counts;  // per row (lane-minor rows of tiles): its three sets' counts
    int64_t rows, rows_e;
    Cursor start;
  };
  static GroupRules group_rules(const Assembly* lanes, const Agent& ag, int32_t* counts) {
    GroupRules g;
    const int64_t n_pre = ag.n_a + ag.n_e + ag.n_i;
    const int64_t tiles = (ag.n_e + V - 1) / V + (ag.n_i + V - 1) / V;
    g.rows_e = (ag.n_e + V - 1) / V * V, g.rows = tiles * V;
    // The group's per-row counts, lane by lane's count slots.
    for (int l = 0; l < V; ++l)
      std::memcpy(counts + 3 * tiles * l, lanes[l].counts + 3 * ag.tile_off,
                  sizeof(int32_t) * 3 * tiles);
    g.counts = counts;
    for (int l = 0; l < V; ++l) {
      const float* par = lanes[l].consts + ag.c_off;
      for (int tgt = 0; tgt < 2; ++tgt) {
        for (int q = 0; q < 3; ++q) g.pop[tgt][q][l] = par[6 * kSetParams + tgt * 3 + q];
        for (int set = 0; set < 3; ++set) {
          const float* p = par + (tgt * 3 + set) * kSetParams;
          for (int q = 0; q < kSetParams; ++q) g.sp[tgt][set][q][l] = p[q];
          g.any[tgt][set] |= p[0] != 0.0f;
          g.kind[tgt][set] = std::max(g.kind[tgt][set], rule_kind(p[6], p[7], p[8]));
        }
      }
    }
    g.start = Cursor{lanes, ag.w_off, g.rows * n_pre / V};
    return g;
  }
  static constexpr size_t kRuleBlocks = (sizeof(GroupRules) + sizeof(Block) - 1) / sizeof(Block);
  // Agent a's rules: made now (a step alone: in `own`, counts in the scratch) or kept in the
  // lifetime (made at its first step).
  static const GroupRules& rules_of(const Assembly* lanes, const Agent& ag, size_t a,
                                    Lifetime* life, Scratch& s, GroupRules& own) {
    if (life == nullptr) return own = group_rules(lanes, ag, s.counts.data());
    auto* kept = reinterpret_cast<GroupRules*>(life->rules.data() + a * kRuleBlocks);
    if (!life->rules_ready)
      new (kept) GroupRules(group_rules(lanes, ag, life->counts.data() + life->counts_off[a]));
    return *kept;
  }
  // A padding row (no synapses) only fills a tile: its activation is never read.
  static inline bool padding(const Agent& ag, const GroupRules& g, int64_t row) {
    return row >= (row < g.rows_e ? ag.n_e : g.rows_e + ag.n_i);
  }

  // One term of a group row's drive (c, w: the slot's constant and weight).
  static inline vf group_term(vf c, vf w, vf x, vf h) {
#ifdef HCCE_TEST_REORDER
    // A deliberately broken variant for the tests: one product associated the other way
    // in this path only, which the equality tests must catch.
    return fma(c, w * x, h);
#else
    return fma(c * w, x, h);
#endif
  }

  // Group path: a row's drive over n slots with the previous step's plasticity of the same
  // slots fused in (a closed loop's steps): each slot's weight is updated from the x it read
  // then (prev: that step's presynaptic values) and the row's activation since (y), then read
  // by this step's drive (pre_t: this step's values). The same operations on the same values
  // as the plasticity pass after one step and the drive pass of the next.
  template <bool kF, bool kTanh>
  static inline vf drive_learn_group(const Rule& r, vf y, const float* prev, const float* pre_t,
                                     const float* c, const int16_t* col, float* w, int64_t n,
                                     vf h) {
    const vf eta = r.eta, s0 = r.s0, a_f = r.a_f, b_f = r.b_f, a_a = r.a_a, a_b = r.a_b;
    const vf b_b = r.b_b;
    auto x = [prev, col](int64_t k) { return load(prev + col[k * V] * V); };
    with_tanh<kTanh>(n, y, x, [=, &h](int64_t k, vf t) {
      const vf w_new = learn_one<kF, kTanh>(eta, s0, a_f, b_f, a_a, a_b, b_b, x(k),
                                            load(w + k * V), t);
      store(w + k * V, w_new);
      h = group_term(load(c + k * V), w_new, load(pre_t + col[k * V] * V), h);
    });
    return h;
  }

  // Group path: the plasticity of one agent of the group, from the presynaptic values its
  // drive read (pre_t) and its rows' new activations (hs).
  static void learn_rows(const Agent& ag, const GroupRules& g, const float* pre_t,
                         const float* hs) {
    Cursor at = g.start;
    for (int64_t row = 0; row < g.rows; ++row) {
      if (padding(ag, g, row)) continue;
      const int tgt = row < g.rows_e ? 0 : 1;
      const int32_t* n = g.counts + 3 * row;
      const vf y = load(hs + row * V);
      for (int set = 0; set < 3; ++set) {
        if (n[set] == 0 || !g.any[tgt][set]) {
          at.run(n[set], [](const float*, const int16_t*, float*, int64_t) {});
          continue;
        }
        const Rule r = rule(g.sp[tgt][set], y);
        const int k_rule = g.kind[tgt][set];
        at.run(n[set], [&](const float*, const int16_t* col, float* w, int64_t len) {
          switch (k_rule) {
            case 2: learn_group<true, true>(r, y, pre_t, col, w, len); break;
            case 1: learn_group<true, false>(r, y, pre_t, col, w, len); break;
            default: learn_group<false, false>(r, y, pre_t, col, w, len);
          }
        });
      }
    }
  }

  static void agent_group(const Assembly* lanes, const Agent& ag, float* const* outputs,
                          ffi::Span<const int64_t> link_meta, const Carry& cy,
                          const GroupRules& g) {
    float* pre_t = cy.xs;  // [n_pre][V]: presynaptic value j of lane l at j V + l
    presynaptic(ag, link_meta, [&](int64_t j, int from, int64_t off, int64_t n) {
      const float* src[V];
      for (int l = 0; l < V; ++l) src[l] = (from == 0 ? outputs[l] : own_i(lanes[l], ag)) + off;
      transpose_copy(src, n, pre_t + j * V);
    });
    const int64_t rows = g.rows, rows_e = g.rows_e;
    // Three passes over the rows, as in the tile path: drives, activations, plasticity; with
    // cy.pending the step before's plasticity is done in the drives' pass instead, and this
    // step's is left to the next (hs keeps the activations, cy.xs the presynaptic values).
    float* hs = cy.hs;  // per row: its drive, then its activation (V floats)
    Cursor at = g.start;
    auto term = [pre_t](const float* c, const int16_t* col, const float* w, int64_t k, vf h) {
      return group_term(load(c + k * V), load(w + k * V), load(pre_t + col[k * V] * V), h);
    };
    auto drive = [&](int64_t m, vf h = vf{}) {  // m slots in one walk (a row's three sets)
      at.run(m, [&](const float* c, const int16_t* col, const float* w, int64_t len) {
        for (int64_t k = 0; k < len; ++k) h = term(c, col, w, k, h);
      });
      return h;
    };
    auto slots_of = [&g](int64_t row) {
      const int32_t* n = g.counts + 3 * row;
      return static_cast<int64_t>(n[0]) + n[1] + n[2];
    };
    if (cy.pending) {
      // The step before's plasticity fused in, set by set (each has its own rule); a row's
      // drive chain now waits behind its slots' updates, so rows are not paired.
      for (int64_t row = 0; row < rows; ++row) {
        if (padding(ag, g, row)) continue;
        const int tgt = row < rows_e ? 0 : 1;
        const int32_t* n = g.counts + 3 * row;
        const vf y = load(hs + row * V);
        vf h = {};
        for (int set = 0; set < 3; ++set) {
          if (n[set] == 0) continue;
          if (!g.any[tgt][set]) {
            h = drive(n[set], h);
            continue;
          }
          const Rule r = rule(g.sp[tgt][set], y);
          const int k_rule = g.kind[tgt][set];
          const float* prev = cy.prev;
          at.run(n[set], [&](const float* c, const int16_t* col, float* w, int64_t len) {
            switch (k_rule) {
              case 2: h = drive_learn_group<true, true>(r, y, prev, pre_t, c, col, w, len, h);
                break;
              case 1: h = drive_learn_group<true, false>(r, y, prev, pre_t, c, col, w, len, h);
                break;
              default: h = drive_learn_group<false, false>(r, y, prev, pre_t, c, col, w, len, h);
            }
          });
        }
        store(hs + row * V, h);
      }
    } else {
      // A row's drive sums its terms in slot order, one dependent FMA after another, and a
      // row has few slots (~10): the core waits on that chain. So two rows' drives are summed
      // side by side, each in its own order (the same numbers; the group path's kernel alone
      // on a real stage-2 epoch's assemblies, B = 16, one thread: 1.08x without learning,
      // 1.05-1.07x with it, docs/performance.md, 2026-12-22).
      int64_t waiting = -1;  // a row waiting for a second one
      for (int64_t row = 0; row < rows; ++row) {
        if (padding(ag, g, row)) continue;
        if (waiting < 0) {
          waiting = row;
          continue;
        }
        const int64_t r1 = waiting, m1 = slots_of(r1), m2 = slots_of(row);
        waiting = -1;
        vf h1 = {}, h2 = {};
        if (!at.run_within(m1 + m2, [&](const float* c, const int16_t* col, const float* w) {
              const float* c2 = c + m1 * V;
              const int16_t* col2 = col + m1 * V;
              const float* w2 = w + m1 * V;
              const int64_t both = std::min(m1, m2);
              for (int64_t k = 0; k < both; ++k) {
                h1 = term(c, col, w, k, h1);
                h2 = term(c2, col2, w2, k, h2);
              }
              for (int64_t k = both; k < m1; ++k) h1 = term(c, col, w, k, h1);
              for (int64_t k = both; k < m2; ++k) h2 = term(c2, col2, w2, k, h2);
            })) {
          h1 = drive(m1);
          h2 = drive(m2);
        }
        store(hs + r1 * V, h1);
        store(hs + row * V, h2);
      }
      if (waiting >= 0) store(hs + waiting * V, drive(slots_of(waiting)));
    }
    for (int64_t row = 0; row < rows; ++row) {
      if (padding(ag, g, row)) continue;
      const int tgt = row < rows_e ? 0 : 1;
      vf a_old;
      for (int l = 0; l < V; ++l) a_old[l] = lanes[l].acts[ag.act_off + row];
      const vf target = 1.0f / (1.0f + vexp(-g.pop[tgt][1] * (load(hs + row * V) - g.pop[tgt][2])));
      const vf y = fma(g.pop[tgt][0], target - a_old, a_old);
      for (int l = 0; l < V; ++l) lanes[l].acts[ag.act_off + row] = y[l];
      store(hs + row * V, y);
    }
    if (cy.learn) learn_rows(ag, g, pre_t, hs);
  }

  // Where group-path agent a's step keeps its Carry: the Scratch for a step alone (life
  // null), else the closed loop's Lifetime.
  static Carry carry_of(Lifetime* life, size_t a, bool learn, Scratch& s) {
    if (life == nullptr) return Carry{s.xs.data(), nullptr, s.tile_vecs.data(), false, learn};
    return Carry{life->pre[life->cur].data() + life->pre_off[a],
                 life->pre[life->cur ^ 1].data() + life->pre_off[a],
                 life->hs.data() + life->hs_off[a], life->pending, false};
  }

  // One group of up to V assemblies: an agent flagged in `modes` (only in a full group) takes
  // the group path, the others the tile path, assembly by assembly. With a Lifetime (a closed
  // loop's steps) the group path's plasticity of each step is left pending for the next
  // one's drive pass, or for finish_group after the last. The tile path learns at the end of
  // each step either way: fused there (its gathered copies kept per assembly, a loop per set)
  // it ran slower (random genomes, B = 64, one thread: 0.88x). hw_gather: the tile path's
  // presynaptic values by the gather instruction where the build has it (gather).
  static void step_group(const Assembly* lanes, int n_lanes, const std::vector<Agent>& agents,
                         ffi::Span<const int64_t> link_meta, int64_t n_sensors, bool learn,
                         bool hw_gather, Scratch& s, Lifetime* life) {
    float* outputs[V];
    const int64_t n_out = static_cast<int64_t>(s.outputs.size()) / V;
    for (int l = 0; l < n_lanes; ++l) {
      outputs[l] = s.outputs.data() + l * n_out;
      outputs_of(lanes[l], agents, n_sensors, outputs[l]);
    }
    // Agents are independent within a step (their inputs are the outputs at t, copied above):
    // the group path's agents first, then the others assembly by assembly, so the tile path
    // streams through one assembly's buffers at a time.
    const bool full = n_lanes == V;
    for (size_t a = 0; a < agents.size(); ++a) {
      if (!full || lanes[0].modes[a] == 0) continue;
      GroupRules own;
      agent_group(lanes, agents[a], outputs, link_meta, carry_of(life, a, learn, s),
                  rules_of(lanes, agents[a], a, life, s, own));
    }
    const auto tiles = kHasHardwareGather && hw_gather ? agent_tiles<kHasHardwareGather>
                                                       : agent_tiles<false>;
    for (int l = 0; l < n_lanes; ++l)
      for (size_t a = 0; a < agents.size(); ++a)
        if (!full || lanes[0].modes[a] == 0)
          tiles(lanes[l], agents[a], outputs[l], link_meta, learn, s);
    if (life != nullptr) {
      life->rules_ready = true;
      life->pending = learn;
      life->cur ^= 1;  // this step's presynaptic values become the step before's
    }
  }

  // The group path's plasticity a closed loop's last step left pending.
  static void finish_group(const Assembly* lanes, int n_lanes, const std::vector<Agent>& agents,
                           Scratch& s, Lifetime& life) {
    if (!life.pending || n_lanes != V) return;
    for (size_t a = 0; a < agents.size(); ++a) {
      if (lanes[0].modes[a] == 0) continue;
      const Carry c = carry_of(&life, a, false, s);
      GroupRules own;
      learn_rows(agents[a], rules_of(lanes, agents[a], a, &life, s, own), c.prev, c.hs);
    }
    life.pending = false;
  }
};

// The agents and buffer sizes of a call, from its attributes and buffers' shapes.
struct Shape {
  std::vector<Agent> agents;
  int64_t batch, n_const, n_w, n_act, n_agents, n_counts, n_e_total, max_pre, max_region;
  int64_t max_tiles, vector;
  bool hw_gather;  // the tile path's presynaptic values by the gather instruction (gather)
};

const char* shape_of(const ffi::Buffer<ffi::F32>& consts, const ffi::Buffer<ffi::S16>& cols,
                     const ffi::Buffer<ffi::S32>& counts, const ffi::Buffer<ffi::S32>& modes,
                     const ffi::Buffer<ffi::S16>& rows, const ffi::Buffer<ffi::F32>& weights_in,
                     const ffi::Buffer<ffi::F32>& acts_in, const ffi::Buffer<ffi::F32>& lesion,
                     ffi::Span<const int64_t> agent_meta, int64_t vector, int64_t gather,
                     Shape& sh) {
  if (vector != 4 && vector != 8 && vector != 16) return "vector must be 4, 8 or 16";
  if (gather != 0 && gather != 1) return "gather must be 0 (scalar loads) or 1 (instruction)";
  sh.hw_gather = gather == 1;
  const auto dims = consts.dimensions();
  if (dims.size() != 2) return "consts must be [batch, n]";
  sh.batch = dims[0], sh.n_const = dims[1], sh.vector = vector;
  sh.n_w = weights_in.dimensions()[1], sh.n_act = acts_in.dimensions()[1];
  sh.n_agents = lesion.dimensions()[1], sh.n_counts = counts.dimensions()[1];
  if (static_cast<int64_t>(agent_meta.size()) != kAgentMeta * sh.n_agents)
    return "agent_meta does not match lesion";
  if (cols.dimensions()[1] != sh.n_w) return "cols do not match the weights";
  if (modes.dimensions()[1] != sh.n_agents) return "modes do not match the agents";
  if (rows.dimensions()[1] != sh.n_act) return "rows do not match the activations";
  sh.agents.resize(sh.n_agents);
  int64_t tiles = 0;
  sh.n_e_total = sh.max_pre = sh.max_region = sh.max_tiles = 0;
  for (int64_t a = 0; a < sh.n_agents; ++a) {
    const int64_t* m = &agent_meta[kAgentMeta * a];
    sh.agents[a] = Agent{m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], sh.n_e_total, tiles};
    sh.n_e_total += m[0];
    sh.max_pre = std::max(sh.max_pre, m[0] + m[1] + m[2]);
    const int64_t agent_tiles = (m[0] + vector - 1) / vector + (m[1] + vector - 1) / vector;
    tiles += agent_tiles;
    sh.max_tiles = std::max(sh.max_tiles, agent_tiles);
    sh.max_region = std::max(sh.max_region, agent_tiles * vector * (m[0] + m[1] + m[2]));
  }
  if (sh.n_counts != 3 * tiles) return "counts do not match the tiles";
  return nullptr;
}

// The assemblies of group `group` (V consecutive ones, fewer at the batch's end) as lanes;
// returns how many. Sensors row b at sensors + b * n_sens.
int lanes_of(const Shape& sh, int64_t group, const ffi::Buffer<ffi::F32>& consts,
             const ffi::Buffer<ffi::S16>& cols, const ffi::Buffer<ffi::S32>& counts,
             const ffi::Buffer<ffi::S32>& modes, const ffi::Buffer<ffi::S16>& rows,
             const ffi::Buffer<ffi::F32>& lesion, float* w, float* act, const float* sensors,
             int64_t n_sens, Assembly* lanes) {
  const int64_t vector = sh.vector;
  const int n_lanes = static_cast<int>(std::min<int64_t>(vector, sh.batch - group * vector));
  for (int l = 0; l < n_lanes; ++l) {
    const int64_t b = group * vector + l;
    lanes[l] = Assembly{consts.typed_data() + b * sh.n_const, cols.typed_data() + b * sh.n_w,
                        counts.typed_data() + b * sh.n_counts, w + b * sh.n_w,
                        act + b * sh.n_act, sensors + b * n_sens,
                        lesion.typed_data() + b * sh.n_agents,
                        modes.typed_data() + b * sh.n_agents, rows.typed_data() + b * sh.n_act};
  }
  return n_lanes;
}

// One brain step of a group's lanes (life: a closed loop's, or null for a step alone).
void step_group(const Shape& sh, const Assembly* lanes, int n_lanes, int64_t n_sens,
                ffi::Span<const int64_t> link_meta, bool learn, Scratch& s, Lifetime* life) {
  if (sh.vector == 4)
    Kernel<4>::step_group(lanes, n_lanes, sh.agents, link_meta, n_sens, learn, sh.hw_gather, s,
                          life);
  else if (sh.vector == 8)
    Kernel<8>::step_group(lanes, n_lanes, sh.agents, link_meta, n_sens, learn, sh.hw_gather, s,
                          life);
  else
    Kernel<16>::step_group(lanes, n_lanes, sh.agents, link_meta, n_sens, learn, sh.hw_gather,
                           s, life);
}

void finish_group(const Shape& sh, const Assembly* lanes, int n_lanes, Scratch& s,
                  Lifetime& life) {
  if (sh.vector == 4)
    Kernel<4>::finish_group(lanes, n_lanes, sh.agents, s, life);
  else if (sh.vector == 8)
    Kernel<8>::finish_group(lanes, n_lanes, sh.agents, s, life);
  else
    Kernel<16>::finish_group(lanes, n_lanes, sh.agents, s, life);
}

// A closed loop's Carry buffers for one group (Lifetime), kept per thread like Scratch and
// started afresh for each group (nothing pending). Every value read is written first.
Lifetime& thread_lifetime(const Shape& sh) {
  static thread_local Lifetime life;
  const int64_t vector = sh.vector;
  life.pre_off.resize(sh.n_agents);
  life.hs_off.resize(sh.n_agents);
  life.counts_off.resize(sh.n_agents);
  int64_t pre = 0, hs = 0, counts = 0;
  for (int64_t a = 0; a < sh.n_agents; ++a) {
    const Agent& ag = sh.agents[a];
    const int64_t rows = ((ag.n_e + vector - 1) / vector + (ag.n_i + vector - 1) / vector) * vector;
    life.pre_off[a] = pre, life.hs_off[a] = hs, life.counts_off[a] = counts;
    pre += (ag.n_a + ag.n_e + ag.n_i) * vector;
    hs += rows * vector;
    counts += 3 * rows;
  }
  life.pre[0].resize(pre);
  life.pre[1].resize(pre);
  life.hs.resize(hs);
  life.counts.resize(counts);
  const size_t blocks = vector == 4    ? Kernel<4>::kRuleBlocks
                        : vector == 8 ? Kernel<8>::kRuleBlocks
                                      : Kernel<16>::kRuleBlocks;
  life.rules.resize(blocks * sh.n_agents);
  life.cur = 0;
  life.pending = life.rules_ready = false;
  return life;
}

int64_t group_count(const Shape& sh) { return (sh.batch + sh.vector - 1) / sh.vector; }

// xs: the tile path's gathered values of an agent's region, or the group path's [n_pre][V].
// Kept per thread from call to call (a closed loop calls this every step, with the same
// sizes): resized, not allocated and zeroed each time. Every value the kernel reads from
// scratch it wrote earlier in the same call, so what a buffer held before does not matter.
Scratch& thread_scratch(const Shape& sh, int64_t n_sens) {
  static thread_local Scratch s;
  const int64_t vector = sh.vector;
  s.outputs.resize((sh.n_e_total + n_sens) * vector);
  s.pre.resize(sh.max_pre);
  s.xs.resize(std::max(sh.max_region, sh.max_pre * vector));
  s.tile_vecs.resize(sh.max_tiles * vector * vector);
  s.counts.resize(sh.n_counts * vector);
  return s;
}

int thread_count(const Shape& sh, int64_t threads) {
  return static_cast<int>(std::max<int64_t>(1, std::min(threads, group_count(sh))));
}

ffi::Error BrainStepImpl(ffi::Buffer<ffi::F32> consts, ffi::Buffer<ffi::S16> cols,
                         ffi::Buffer<ffi::S32> counts, ffi::Buffer<ffi::S32> modes,
                         ffi::Buffer<ffi::S16> rows,
                         ffi::Buffer<ffi::F32> weights_in, ffi::Buffer<ffi::F32> acts_in,
                         ffi::Buffer<ffi::F32> sensors, ffi::Buffer<ffi::F32> lesion,
                         ffi::ResultBuffer<ffi::F32> weights_out,
                         ffi::ResultBuffer<ffi::F32> acts_out,
                         ffi::Span<const int64_t> agent_meta,
                         ffi::Span<const int64_t> link_meta, int64_t learn, int64_t threads,
                         int64_t vector, int64_t gather) {
  Shape sh;
  if (const char* why = shape_of(consts, cols, counts, modes, rows, weights_in, acts_in, lesion,
                                 agent_meta, vector, gather, sh))
    return ffi::Error::InvalidArgument(std::string("hcce brain step: ") + why);
  const int64_t n_sens = sensors.dimensions()[1];
  float* w = weights_out->typed_data();
  float* act = acts_out->typed_data();
  // Without buffer donation XLA hands separate outputs: start them from the inputs.
  if (w != weights_in.typed_data())
    std::memcpy(w, weights_in.typed_data(), sizeof(float) * sh.batch * sh.n_w);
  if (act != acts_in.typed_data())
    std::memcpy(act, acts_in.typed_data(), sizeof(float) * sh.batch * sh.n_act);
#pragma omp parallel num_threads(thread_count(sh, threads))
  {
    Scratch& s = thread_scratch(sh, n_sens);
    // Assemblies differ in how many synapses are live: hand groups out one at a time.
#pragma omp for schedule(dynamic, 1)
    for (int64_t group = 0; group < group_count(sh); ++group)
    {
      Assembly lanes[16];
      const int n = lanes_of(sh, group, consts, cols, counts, modes, rows, lesion, w, act,
                             sensors.typed_data(), n_sens, lanes);
      step_group(sh, lanes, n, n_sens, link_meta, learn != 0, s, nullptr);
    }
  }
  return ffi::Error::Success();
}

// A whole lifetime (or any number of steps) of the closed loop in one call: per step a
// group's brain step, then its robots' read-out, world step, measures and next observation
// (env_world.h). The same arithmetic as a scan of HcceBrainStep and HcceEnvStep
// calls, so the same numbers bit for bit (tested), without the scan's per-step work.
ffi::Error ClosedLoopImpl(ffi::Buffer<ffi::F32> consts, ffi::Buffer<ffi::S16> cols,
                          ffi::Buffer<ffi::S32> counts, ffi::Buffer<ffi::S32> modes,
                          ffi::Buffer<ffi::S16> rows, ffi::Buffer<ffi::F32> weights_in,
                          ffi::Buffer<ffi::F32> acts_in, ffi::Buffer<ffi::F32> lesion,
                          ffi::Buffer<ffi::S32> schedule, ffi::Buffer<ffi::F32> noise,
                          ffi::Buffer<ffi::F32> obs_in, ffi::Buffer<ffi::F32> env_f_in,
                          ffi::Buffer<ffi::S32> env_i_in, ffi::Buffer<ffi::F32> acc_f_in,
                          ffi::Buffer<ffi::S32> acc_i_in,
                          ffi::ResultBuffer<ffi::F32> weights_out,
                          ffi::ResultBuffer<ffi::F32> acts_out,
                          ffi::ResultBuffer<ffi::F32> env_f, ffi::ResultBuffer<ffi::S32> env_i,
                          ffi::ResultBuffer<ffi::F32> acc_f, ffi::ResultBuffer<ffi::S32> acc_i,
                          ffi::Span<const int64_t> agent_meta,
                          ffi::Span<const int64_t> link_meta, int64_t learn, int64_t threads,
                          int64_t vector, int64_t gather, ffi::Span<const float> world,
                          ffi::Span<const int64_t> sizes, ffi::Span<const float> readout) {
  Shape sh;
  if (const char* why = shape_of(consts, cols, counts, modes, rows, weights_in, acts_in, lesion,
                                 agent_meta, vector, gather, sh))
    return ffi::Error::InvalidArgument(std::string("hcce closed loop: ") + why);
  hcce_env::Constants k;
  if (const char* why = hcce_env::parse(world.begin(), world.size(), sizes.begin(), sizes.size(),
                                        readout.begin(), readout.size(), k))
    return ffi::Error::InvalidArgument(std::string("hcce closed loop: ") + why);
  const auto nd = noise.dimensions();
  const int64_t batch = sh.batch, n_obs = obs_in.dimensions()[1];
  const int64_t steps = nd[0], groups = nd[1], n_pairs = schedule.dimensions()[1];
  const int64_t nef = env_f_in.dimensions()[1], nei = env_i_in.dimensions()[1];
  const int64_t naf = acc_f_in.dimensions()[1], nai = acc_i_in.dimensions()[1];
  if (nd.size() != 3 || nd[2] != hcce_env::kObs || n_obs != hcce_env::kObs || groups < 1 ||
      batch % groups != 0 || n_pairs != 2 * k.z.trials || nef != 5 + 3 * n_pairs ||
      nei != 11 + n_pairs)
    return ffi::Error::InvalidArgument("hcce closed loop: env buffers do not match the protocol");
  const int64_t per_group = batch / groups;
  auto start = [](auto* out, const auto* in, int64_t n) {
    if (out != in) std::memcpy(out, in, sizeof(*in) * n);
  };
  float* w = weights_out->typed_data();
  float* act = acts_out->typed_data();
  start(w, weights_in.typed_data(), batch * sh.n_w);
  start(act, acts_in.typed_data(), batch * sh.n_act);
  start(env_f->typed_data(), env_f_in.typed_data(), batch * nef);
  start(env_i->typed_data(), env_i_in.typed_data(), batch * nei);
  start(acc_f->typed_data(), acc_f_in.typed_data(), batch * naf);
  start(acc_i->typed_data(), acc_i_in.typed_data(), batch * nai);
  std::vector<float> obs(obs_in.typed_data(), obs_in.typed_data() + batch * n_obs);
  // A group's brains read only their own robots' observations, and a robot only its own
  // brain: each group of V assemblies goes through the whole lifetime on its own, so its
  // state stays in the core's caches from step to step (a step of every group, then the next,
  // would stream the whole batch's weights through them each step). The same operations on
  // the same values in every order.
#pragma omp parallel num_threads(thread_count(sh, threads))
  {
    Scratch& s = thread_scratch(sh, n_obs);
#pragma omp for schedule(dynamic, 1)
    for (int64_t group = 0; group < group_count(sh); ++group) {
      const int64_t first = group * sh.vector, end = std::min(batch, first + sh.vector);
      Assembly lanes[16];
      const int n = lanes_of(sh, group, consts, cols, counts, modes, rows, lesion, w, act,
                             obs.data(), n_obs, lanes);
      Lifetime& life = thread_lifetime(sh);
      for (int64_t t = 0; t < steps; ++t) {
        step_group(sh, lanes, n, n_obs, link_meta, learn != 0, s, &life);
        const float* noise_t = noise.typed_data() + t * groups * hcce_env::kObs;
        for (int64_t b = first; b < end; ++b)
          hcce_env::robot_step(k, act + b * sh.n_act,
                               lesion.typed_data()[b * sh.n_agents + k.z.motor_agent],
                               schedule.typed_data() + b * n_pairs,
                               noise_t + (b / per_group) * hcce_env::kObs,
                               env_f->typed_data() + b * nef, env_i->typed_data() + b * nei,
                               acc_f->typed_data() + b * naf, acc_i->typed_data() + b * nai,
                               obs.data() + b * n_obs, nullptr);
      }
      finish_group(sh, lanes, n, s, life);
    }
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(HcceBrainStep, BrainStepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S16>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S16>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Attr<ffi::Span<const int64_t>>("agent_meta")
                                  .Attr<ffi::Span<const int64_t>>("link_meta")
                                  .Attr<int64_t>("learn")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("vector")
                                  .Attr<int64_t>("gather"));

XLA_FFI_DEFINE_HANDLER_SYMBOL(HcceClosedLoop, ClosedLoopImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()  // consts
                                  .Arg<ffi::Buffer<ffi::S16>>()  // cols
                                  .Arg<ffi::Buffer<ffi::S32>>()  // counts
                                  .Arg<ffi::Buffer<ffi::S32>>()  // modes
                                  .Arg<ffi::Buffer<ffi::S16>>()  // rows
                                  .Arg<ffi::Buffer<ffi::F32>>()  // weights
                                  .Arg<ffi::Buffer<ffi::F32>>()  // acts
                                  .Arg<ffi::Buffer<ffi::F32>>()  // lesion
                                  .Arg<ffi::Buffer<ffi::S32>>()  // schedule
                                  .Arg<ffi::Buffer<ffi::F32>>()  // noise [steps, G, 24]
                                  .Arg<ffi::Buffer<ffi::F32>>()  // first observation
                                  .Arg<ffi::Buffer<ffi::F32>>()  // env_f
                                  .Arg<ffi::Buffer<ffi::S32>>()  // env_i
                                  .Arg<ffi::Buffer<ffi::F32>>()  // acc_f
                                  .Arg<ffi::Buffer<ffi::S32>>()  // acc_i
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Attr<ffi::Span<const int64_t>>("agent_meta")
                                  .Attr<ffi::Span<const int64_t>>("link_meta")
                                  .Attr<int64_t>("learn")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("vector")
                                  .Attr<int64_t>("gather")
                                  .Attr<ffi::Span<const float>>("world")
                                  .Attr<ffi::Span<const int64_t>>("sizes")
                                  .Attr<ffi::Span<const float>>("readout"));
