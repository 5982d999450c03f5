// hcce native CPU kernel: one synchronous network step with plasticity (DESIGN §3.1-§3.2),
// for B assemblies laid out as SIMD lanes (assemblies on the innermost axis, DESIGN §9).
//
// Per lane group g, every float buffer is [g][item][lane]:
//   consts : per agent, C rows [n_post][n_pre] (sign * gain * mask / count folded), then per
//            set 9 values (eta, c0..c4, s0..s2), then per population alpha, beta, theta;
//   weights: per agent, W rows [n_post][n_pre], updated in place;
//   acts   : per agent a_E then a_I, updated in place;
//   sensors: the readings; lesion: one value per agent (1 = silenced).
//   cols   : int32 [g][n_weights], per row the columns whose C is non-zero in some lane of the
//            group, ascending (computed once per lifetime from consts); counts: int32
//            [g][n_rows], how many. Columns whose C is 0 in every lane are never read or
//            updated: they cannot change any activation.
// A row's columns are the agent's afferent terminals (links concatenated), then its E, then
// its I neurons. For each target row, the drive is summed, the activation updated, and the
// same row (still in L1) updated by the rule in its coefficient form (hcce.neural.rules):
// with y fixed per row, every term is affine in x except the tanh covariance:
//   F = aF x + bF + s0 tanh(4 (1 - |x - y|) - 2),  A = c0 y x + F+,  B = aB x + bB - |F|,
//   w <- clip(w + eta (A + w B), 0, 1).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

#ifndef HCCE_LANES
#define HCCE_LANES 8
#endif
constexpr int L = HCCE_LANES;
constexpr int kAgentMeta = 8;  // n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links

namespace {

// One lane group as a GCC vector of the machine's native width (set by the build: 16 floats
// for AVX-512, 8 for AVX2), so it lives in one register.
typedef float vf __attribute__((vector_size(4 * L)));

inline vf splat(float v) { return vf{} + v; }
inline vf vmax(vf a, vf b) { return a > b ? a : b; }
inline vf vmin(vf a, vf b) { return a < b ? a : b; }
inline vf vabs(vf a) { return a < 0.0f ? -a : a; }
inline vf load(const float* p) {
  vf v;
  std::memcpy(&v, p, sizeof(vf));
  return v;
}
inline void store(float* p, vf v) { std::memcpy(p, &v, sizeof(vf)); }
inline bool any_nonzero(vf v) {
  bool any = false;
  for (int l = 0; l < L; ++l) any |= v[l] != 0.0f;
  return any;
}

// tanh by its (7, 6) Pade approximant: error < 2e-7 in float32 on [-2, 2], the whole range of
// the covariance rule's argument for x, y in [0, 1]; a rational function vectorises.
inline vf tanh_pade(vf z) {
  const vf z2 = z * z;
  return z * (135135.0f + z2 * (17325.0f + z2 * (378.0f + z2))) /
         (135135.0f + z2 * (62370.0f + z2 * (3150.0f + 28.0f * z2)));
}

// exp for the sigmoid, vectorised: 2^n * p(r) with n = round(z / ln 2), r = z - n ln 2 (ln 2
// split in two for exactness) and p a degree-6 Taylor polynomial; relative error ~2e-7 over
// the clamped range, where a call to expf per lane would not vectorise.
typedef int32_t vi __attribute__((vector_size(4 * L)));
inline vf vfloor(vf x) {
  const vf t = __builtin_convertvector(__builtin_convertvector(x, vi), vf);  // trunc
  return t > x ? t - 1.0f : t;
}

inline vf vexp(vf z) {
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

struct Agent {
  int64_t n_e, n_i, n_a, c_off, w_off, act_off, link_start, n_links;
};

struct Group {
  const float* consts;
  const int32_t* cols;
  const int32_t* counts;
  float* weights;
  float* acts;
  const float* sensors;
  const float* lesion;
};

// Plasticity of one row's active synapses from one source segment [first, last).
inline void learn_segment(const vf* sp, vf y, const int32_t* first, const int32_t* last,
                          const float* pre, float* w_row) {
  const vf eta = sp[0], c0 = sp[1], c1 = sp[2], c2 = sp[3], c3 = sp[4], c4 = sp[5];
  const vf s0 = sp[6], s1 = sp[7], s2 = sp[8];
  const vf two_y_m1 = 2.0f * y - 1.0f;
  const vf a_f = s1 * y * two_y_m1 + 2.0f * s2 * two_y_m1;  // G and c are affine in x
  const vf b_f = -s2 * two_y_m1;
  const vf a_a = c0 * y;
  const vf a_b = c1 * y + c3, b_b = c2 * y + c4 * y * y;
  const bool tanh_term = any_nonzero(s0);
  for (const int32_t* it = first; it != last; ++it) {
    const vf x = load(pre + *it * L);
    vf f = a_f * x + b_f;
    if (tanh_term) f += s0 * tanh_pade(2.0f - 4.0f * vabs(x - y));
    const vf w = load(w_row + *it * L);
    const vf dw = a_a * x + vmax(f, splat(0.0f)) + w * (a_b * x + b_b - vabs(f));
    store(w_row + *it * L, vmin(vmax(w + eta * dw, splat(0.0f)), splat(1.0f)));
  }
}

void step_group(const Group& g, const std::vector<Agent>& agents,
                ffi::Span<const int64_t> link_meta, int64_t n_sensors, bool learn,
                std::vector<float>& outputs, std::vector<float>& pre) {
  // Every link source's outputs at t: agents' E activations (0 if silenced), then sensors.
  int64_t out = 0;
  for (size_t a = 0; a < agents.size(); ++a) {
    const vf keep = 1.0f - load(g.lesion + a * L);
    for (int64_t k = 0; k < agents[a].n_e; ++k, ++out)
      store(&outputs[out * L], load(g.acts + (agents[a].act_off + k) * L) * keep);
  }
  std::memcpy(&outputs[out * L], g.sensors, sizeof(float) * n_sensors * L);

  int64_t own = 0;  // offset of this agent's E outputs in `outputs`
  for (const Agent& ag : agents) {
    const int64_t n_pre = ag.n_a + ag.n_e + ag.n_i, n_post = ag.n_e + ag.n_i;
    // Presynaptic vector at t, copied before this agent's activations are overwritten.
    int64_t j = 0;
    for (int64_t k = 0; k < ag.n_links; ++k) {
      const int64_t off = link_meta[2 * (ag.link_start + k)];
      const int64_t size = link_meta[2 * (ag.link_start + k) + 1];
      std::memcpy(&pre[j * L], &outputs[off * L], sizeof(float) * size * L);
      j += size;
    }
    std::memcpy(&pre[j * L], &outputs[own * L], sizeof(float) * ag.n_e * L);
    j += ag.n_e;
    std::memcpy(&pre[j * L], g.acts + (ag.act_off + ag.n_e) * L, sizeof(float) * ag.n_i * L);
    own += ag.n_e;

    const float* c_rows = g.consts + ag.c_off * L;
    const vf* set_par = reinterpret_cast<const vf*>(c_rows + n_post * n_pre * L);
    const float* pop_par = c_rows + (n_post * n_pre + 6 * 9) * L;
    for (int64_t n = 0; n < n_post; ++n) {
      const int tgt = n < ag.n_e ? 0 : 1;
      const float* c_row = c_rows + n * n_pre * L;
      float* w_row = g.weights + (ag.w_off + n * n_pre) * L;
      const int32_t* cols = g.cols + ag.w_off + n * n_pre;
      const int32_t* end = cols + g.counts[ag.act_off + n];
      vf h = {};
      for (const int32_t* it = cols; it != end; ++it)
        h += load(c_row + *it * L) * load(w_row + *it * L) * load(&pre[*it * L]);
      const vf alpha = load(pop_par + tgt * 3 * L), beta = load(pop_par + (tgt * 3 + 1) * L);
      const vf theta = load(pop_par + (tgt * 3 + 2) * L);
      const vf z = beta * (h - theta);
      const vf target = 1.0f / (1.0f + vexp(-z));
      float* act = g.acts + (ag.act_off + n) * L;
      const vf y = load(act) + alpha * (target - load(act));
      store(act, y);
      if (!learn) continue;
      // The active columns are ascending, so each source segment is a contiguous run.
      const int32_t* split_e = std::lower_bound(cols, end, static_cast<int32_t>(ag.n_a));
      const int32_t* split_i = std::lower_bound(split_e, end, static_cast<int32_t>(ag.n_a + ag.n_e));
      const vf* sp = set_par + tgt * 3 * 9;
      learn_segment(sp, y, cols, split_e, pre.data(), w_row);
      learn_segment(sp + 9, y, split_e, split_i, pre.data(), w_row);
      learn_segment(sp + 18, y, split_i, end, pre.data(), w_row);
    }
  }
}

ffi::Error BrainStepImpl(ffi::Buffer<ffi::F32> consts, ffi::Buffer<ffi::S32> cols,
                         ffi::Buffer<ffi::S32> counts, ffi::Buffer<ffi::F32> weights_in,
                         ffi::Buffer<ffi::F32> acts_in, ffi::Buffer<ffi::F32> sensors,
                         ffi::Buffer<ffi::F32> lesion, ffi::ResultBuffer<ffi::F32> weights_out,
                         ffi::ResultBuffer<ffi::F32> acts_out,
                         ffi::Span<const int64_t> agent_meta,
                         ffi::Span<const int64_t> link_meta, int64_t learn, int64_t threads) {
  const auto dims = consts.dimensions();
  if (dims.size() != 3 || dims[2] != L)
    return ffi::Error::InvalidArgument("hcce brain step: consts must be [groups, n, lanes]");
  const int64_t groups = dims[0], n_const = dims[1];
  const int64_t n_w = weights_in.dimensions()[1], n_act = acts_in.dimensions()[1];
  const int64_t n_sens = sensors.dimensions()[1], n_agents = lesion.dimensions()[1];
  if (static_cast<int64_t>(agent_meta.size()) != kAgentMeta * n_agents)
    return ffi::Error::InvalidArgument("hcce brain step: agent_meta does not match lesion");
  std::vector<Agent> agents(n_agents);
  int64_t n_e_total = 0, max_pre = 0;
  for (int64_t a = 0; a < n_agents; ++a) {
    const int64_t* m = &agent_meta[kAgentMeta * a];
    agents[a] = Agent{m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7]};
    n_e_total += m[0];
    max_pre = std::max(max_pre, m[0] + m[1] + m[2]);
  }
  float* w = weights_out->typed_data();
  float* act = acts_out->typed_data();
  // Without buffer donation XLA hands separate outputs: start them from the inputs.
  if (w != weights_in.typed_data())
    std::memcpy(w, weights_in.typed_data(), sizeof(float) * groups * n_w * L);
  if (act != acts_in.typed_data())
    std::memcpy(act, acts_in.typed_data(), sizeof(float) * groups * n_act * L);
#pragma omp parallel num_threads(static_cast<int>(std::max<int64_t>(1, std::min(threads, groups))))
  {
    std::vector<float> outputs((n_e_total + n_sens) * L), pre(max_pre * L);
#pragma omp for schedule(static)
    for (int64_t k = 0; k < groups; ++k) {
      const Group g{consts.typed_data() + k * n_const * L,
                    cols.typed_data() + k * n_w,
                    counts.typed_data() + k * n_act,
                    w + k * n_w * L,
                    act + k * n_act * L,
                    sensors.typed_data() + k * n_sens * L,
                    lesion.typed_data() + k * n_agents * L};
      step_group(g, agents, link_meta, n_sens, learn != 0, outputs, pre);
    }
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(HcceBrainStep, BrainStepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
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
                                  .Attr<int64_t>("threads"));

extern "C" int hcce_brain_lanes() { return L; }
