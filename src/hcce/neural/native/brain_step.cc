// hcce native CPU kernel: one synchronous network step with plasticity (DESIGN §3.1-§3.2) for
// B assemblies, one assembly at a time per thread, each target row's *live* synapses only.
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
// hcce.neural.native.step builds these buffers (and documents the packing).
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
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

constexpr int kAgentMeta = 8;   // n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links
constexpr int kSetParams = 9;

namespace {

struct Agent {
  int64_t n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links;
};

struct Assembly {
  const float* consts;
  const int16_t* cols;
  const int32_t* counts;
  float* weights;
  float* acts;
  const float* sensors;
  const float* lesion;
};

struct Scratch {
  std::vector<float> outputs, pre, xs;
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
  static inline vf vmax(vf a, vf b) { return a > b ? a : b; }
  static inline vf vmin(vf a, vf b) { return a < b ? a : b; }
  static inline vf vabs(vf a) { return a < 0.0f ? -a : a; }
  static inline vf load(const float* p) {
    vf v;
    std::memcpy(&v, p, sizeof(vf));
    return v;
  }
  static inline void store(float* p, vf v) { std::memcpy(p, &v, sizeof(vf)); }
  // The indices are read as scalars: converting them to a vector first costs an extract per
  // lane, more than the loads themselves.
  static inline vf gather(const float* base, const int16_t* idx) {
    vf v;
    for (int l = 0; l < V; ++l) v[l] = base[idx[l]];
    return v;
  }

  // tanh by its (7, 6) Pade approximant: error < 2e-7 in float32 on [-2, 2], the whole range of
  // the covariance rule's argument for x, y in [0, 1]; a rational function vectorises.
  static inline vf tanh_pade(vf z) {
    const vf z2 = z * z;
    return z * (135135.0f + z2 * (17325.0f + z2 * (378.0f + z2))) /
           (135135.0f + z2 * (62370.0f + z2 * (3150.0f + 28.0f * z2)));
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
    const vf n = vfloor(z * 1.44269504f + 0.5f);
    const vf r = (z - n * 0.693145752f) - n * 1.42860677e-6f;
    vf p = splat(1.0f / 720.0f);
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    const vi bits = (__builtin_convertvector(n, vi) + 127) << 23;
    vf scale;
    std::memcpy(&scale, &bits, sizeof(vf));
    return p * scale;
  }

  // Plasticity of one set's first n slots of a tile (lanes = rows with activation y). kF: the
  // rule has a soft-bounded term F (rules 4, 7, 9; the others skip it exactly: F = 0), kTanh:
  // that term is the covariance tanh (rule 4).
  template <bool kF, bool kTanh>
  static inline void learn_set(const float* sp, vf y, const float* xs, float* w, int64_t n) {
    const float c0 = sp[1], c1 = sp[2], c2 = sp[3], c3 = sp[4], c4 = sp[5];
    const float s0_s = sp[6], s1 = sp[7], s2 = sp[8];
    const vf two_y_m1 = 2.0f * y - 1.0f;
    const vf a_f = s1 * y * two_y_m1 + 2.0f * s2 * two_y_m1;  // G and c are affine in x
    const vf b_f = -s2 * two_y_m1;
    const vf a_a = c0 * y;
    const vf a_b = c1 * y + c3, b_b = c2 * y + c4 * y * y;
    const vf eta = splat(sp[0]), s0 = splat(s0_s);
    for (int64_t k = 0; k < n; ++k) {
      const vf x = load(xs + k * V);
      const vf w_old = load(w + k * V);
      vf dw;
      if (kF) {
        vf f = a_f * x + b_f;
        if (kTanh) f += s0 * tanh_pade(2.0f - 4.0f * vabs(x - y));
        dw = a_a * x + vmax(f, splat(0.0f)) + w_old * (a_b * x + b_b - vabs(f));
      } else {
        dw = a_a * x + w_old * (a_b * x + b_b);
      }
      store(w + k * V, vmin(vmax(w_old + eta * dw, splat(0.0f)), splat(1.0f)));
    }
  }

  static void step_assembly(const Assembly& g, const std::vector<Agent>& agents,
                     ffi::Span<const int64_t> link_meta, int64_t n_sensors, bool learn,
                     Scratch& s) {
    // Every link source's outputs at t: agents' E activations (0 if silenced), then sensors.
    float* outputs = s.outputs.data();
    int64_t out = 0;
    for (size_t a = 0; a < agents.size(); ++a) {
      const float keep = 1.0f - g.lesion[a];
      for (int64_t k = 0; k < agents[a].n_e; ++k, ++out)
        outputs[out] = g.acts[agents[a].act_off + k] * keep;
    }
    std::memcpy(outputs + out, g.sensors, sizeof(float) * n_sensors);

    float* pre = s.pre.data();
    float* xs = s.xs.data();
    int64_t own = 0;   // offset of this agent's E outputs in `outputs`
    int64_t tile = 0;  // index of the agent's first tile in `counts`
    int64_t slot = 0;  // start of the next tile and set's slots in consts, cols, weights
    for (const Agent& ag : agents) {
      const int64_t n_pre = ag.n_a + ag.n_e + ag.n_i;
      const int64_t tiles_e = (ag.n_e + V - 1) / V, tiles_i = (ag.n_i + V - 1) / V;
      // Presynaptic vector at t, copied before this agent's activations are overwritten.
      int64_t j = 0;
      for (int64_t k = 0; k < ag.n_links; ++k) {
        const int64_t off = link_meta[2 * (ag.link_start + k)];
        const int64_t size = link_meta[2 * (ag.link_start + k) + 1];
        std::memcpy(pre + j, outputs + off, sizeof(float) * size);
        j += size;
      }
      std::memcpy(pre + j, outputs + own, sizeof(float) * ag.n_e);
      j += ag.n_e;
      std::memcpy(pre + j, g.acts + ag.act_off + tiles_e * V, sizeof(float) * ag.n_i);
      own += ag.n_e;

      const int64_t set_start[3] = {0, ag.n_a, ag.n_a + ag.n_e};
      const float* set_par = g.consts + ag.c_off;
      const float* pop_par = set_par + 6 * kSetParams;
      for (int64_t t = 0; t < tiles_e + tiles_i; ++t, ++tile) {
        const int tgt = t < tiles_e ? 0 : 1;
        const int32_t* count = g.counts + 3 * tile;
        int64_t block[3];  // where each set's slots start in the packed buffers
        vf h = {};
        for (int set = 0; set < 3; ++set) {
          const int64_t n = count[set], first = set_start[set] * V;
          block[set] = slot;
          const float* c = g.consts + slot;
          const float* w = g.weights + slot;
          const int16_t* col = g.cols + slot;
          for (int64_t k = 0; k < n; ++k) {
            const vf x = gather(pre, col + k * V);
            store(xs + first + k * V, x);
            h += load(c + k * V) * load(w + k * V) * x;
          }
          slot += n * V;
        }
        const vf alpha = splat(pop_par[tgt * 3]), beta = splat(pop_par[tgt * 3 + 1]);
        const vf theta = splat(pop_par[tgt * 3 + 2]);
        const vf target = 1.0f / (1.0f + vexp(-beta * (h - theta)));
        float* act = g.acts + ag.act_off + t * V;
        const vf y = load(act) + alpha * (target - load(act));
        store(act, y);
        if (!learn) continue;
        for (int set = 0; set < 3; ++set) {
          const int64_t first = set_start[set] * V, n = count[set];
          const float* sp = set_par + (tgt * 3 + set) * kSetParams;
          if (n == 0 || sp[0] == 0.0f) continue;
          float* w = g.weights + block[set];
          if (sp[6] != 0.0f)
            learn_set<true, true>(sp, y, xs + first, w, n);
          else if (sp[7] != 0.0f || sp[8] != 0.0f)
            learn_set<true, false>(sp, y, xs + first, w, n);
          else
            learn_set<false, false>(sp, y, xs + first, w, n);
        }
      }
    }
  }
};

ffi::Error BrainStepImpl(ffi::Buffer<ffi::F32> consts, ffi::Buffer<ffi::S16> cols,
                         ffi::Buffer<ffi::S32> counts, ffi::Buffer<ffi::F32> weights_in,
                         ffi::Buffer<ffi::F32> acts_in, ffi::Buffer<ffi::F32> sensors,
                         ffi::Buffer<ffi::F32> lesion, ffi::ResultBuffer<ffi::F32> weights_out,
                         ffi::ResultBuffer<ffi::F32> acts_out,
                         ffi::Span<const int64_t> agent_meta,
                         ffi::Span<const int64_t> link_meta, int64_t learn, int64_t threads,
                         int64_t vector) {
  if (vector != 4 && vector != 8 && vector != 16)
    return ffi::Error::InvalidArgument("hcce brain step: vector must be 4, 8 or 16");
  const auto dims = consts.dimensions();
  if (dims.size() != 2)
    return ffi::Error::InvalidArgument("hcce brain step: consts must be [batch, n]");
  const int64_t batch = dims[0], n_const = dims[1];
  const int64_t n_w = weights_in.dimensions()[1], n_act = acts_in.dimensions()[1];
  const int64_t n_sens = sensors.dimensions()[1], n_agents = lesion.dimensions()[1];
  const int64_t n_counts = counts.dimensions()[1];
  if (static_cast<int64_t>(agent_meta.size()) != kAgentMeta * n_agents)
    return ffi::Error::InvalidArgument("hcce brain step: agent_meta does not match lesion");
  if (cols.dimensions()[1] != n_w)
    return ffi::Error::InvalidArgument("hcce brain step: cols do not match the weights");
  std::vector<Agent> agents(n_agents);
  int64_t n_e_total = 0, max_pre = 0, tiles = 0;
  for (int64_t a = 0; a < n_agents; ++a) {
    const int64_t* m = &agent_meta[kAgentMeta * a];
    agents[a] = Agent{m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7]};
    n_e_total += m[0];
    max_pre = std::max(max_pre, m[0] + m[1] + m[2]);
    tiles += (m[0] + vector - 1) / vector + (m[1] + vector - 1) / vector;
  }
  if (n_counts != 3 * tiles)
    return ffi::Error::InvalidArgument("hcce brain step: counts do not match the tiles");
  float* w = weights_out->typed_data();
  float* act = acts_out->typed_data();
  // Without buffer donation XLA hands separate outputs: start them from the inputs.
  if (w != weights_in.typed_data())
    std::memcpy(w, weights_in.typed_data(), sizeof(float) * batch * n_w);
  if (act != acts_in.typed_data())
    std::memcpy(act, acts_in.typed_data(), sizeof(float) * batch * n_act);
#pragma omp parallel num_threads(static_cast<int>(std::max<int64_t>(1, std::min(threads, batch))))
  {
    Scratch s{std::vector<float>(n_e_total + n_sens), std::vector<float>(max_pre),
              std::vector<float>(max_pre * vector)};
    // Assemblies differ in how many synapses are live: hand them out a few at a time.
#pragma omp for schedule(dynamic, 2)
    for (int64_t b = 0; b < batch; ++b) {
      const Assembly g{consts.typed_data() + b * n_const, cols.typed_data() + b * n_w,
                       counts.typed_data() + b * n_counts, w + b * n_w,
                       act + b * n_act, sensors.typed_data() + b * n_sens,
                       lesion.typed_data() + b * n_agents};
      if (vector == 4)
        Kernel<4>::step_assembly(g, agents, link_meta, n_sens, learn != 0, s);
      else if (vector == 8)
        Kernel<8>::step_assembly(g, agents, link_meta, n_sens, learn != 0, s);
      else
        Kernel<16>::step_assembly(g, agents, link_meta, n_sens, learn != 0, s);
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
                                  .Attr<int64_t>("vector"));
