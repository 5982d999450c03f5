// The closed loop's per-step work outside the brain, in one call (docs/model.md §4, §5, §10):
// the motor read-out, the world step (kinematics, collision, protocol, the next observation)
// and the measures' accumulators, for B robots, as an XLA FFI handler.
//
// It computes what hcce.brain.rollout's XLA step computes (hcce.neural.network's read-out,
// hcce.world.env.step_noisy, hcce.brain.measures.update), in the same order, float32, with
// two differences that make its numbers its own: sines and cosines are this file's
// polynomials (the same bits on every CPU), and no product is fused into an add unless written
// so (XLA:CPU contracts where LLVM finds a multiply-add). Trajectories therefore agree with the
// XLA step to float32 rounding for a while, then drift apart as a chaotic closed loop does;
// tests compare the two over short horizons and check the accumulators exactly on the same
// inputs.
//
// Buffers, one row per robot (hcce.brain.native_env documents the packing):
//   acts [B, n_act]: the brain's activations after this step (the native kernel's buffer);
//   lesion [B, n_agents]; schedule [B, 2T] strategy per pair; noise [G, 24]: the next
//   observation's noise, robot b uses row b / (B / G);
//   env_f [B, 5 + 3·2T]: x, y, heading, progress, reward, then the start poses (x, y, heading);
//   env_i [B, 11 + 2T]: t, pair, k, phase, choice, reward_count, bumps, bump, cue_side,
//     correct_side, done, then the cue side of every pair;
//   acc_f, acc_i: the measures' accumulators (float and int parts);
// results: env_f, env_i, acc_f, acc_i (in place), the next observation obs [B, 24] and the
// step's record for traces [B, 12] (write_trace).
#include <cstdint>
#include <cstring>
#include <string>

#include "env_world.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace hcce_env;

ffi::Error EnvStepImpl(ffi::Buffer<ffi::F32> acts, ffi::Buffer<ffi::F32> lesion,
                       ffi::Buffer<ffi::S32> schedule, ffi::Buffer<ffi::F32> noise,
                       ffi::Buffer<ffi::F32> env_f_in, ffi::Buffer<ffi::S32> env_i_in,
                       ffi::Buffer<ffi::F32> acc_f_in, ffi::Buffer<ffi::S32> acc_i_in,
                       ffi::ResultBuffer<ffi::F32> env_f, ffi::ResultBuffer<ffi::S32> env_i,
                       ffi::ResultBuffer<ffi::F32> acc_f, ffi::ResultBuffer<ffi::S32> acc_i,
                       ffi::ResultBuffer<ffi::F32> obs, ffi::ResultBuffer<ffi::F32> trace,
                       ffi::Span<const float> world,
                       ffi::Span<const int64_t> sizes, ffi::Span<const float> readout) {
  Constants k;
  if (const char* why = parse(world.begin(), world.size(), sizes.begin(), sizes.size(),
                              readout.begin(), readout.size(), k))
    return ffi::Error::InvalidArgument(std::string("hcce env step: ") + why);
  const Sizes& z = k.z;
  const int64_t batch = acts.dimensions()[0], n_act = acts.dimensions()[1];
  const int64_t n_agents = lesion.dimensions()[1], n_pairs = schedule.dimensions()[1];
  const int64_t groups = noise.dimensions()[0];
  const int64_t nef = env_f_in.dimensions()[1], nei = env_i_in.dimensions()[1];
  const int64_t naf = acc_f_in.dimensions()[1], nai = acc_i_in.dimensions()[1];
  if (n_pairs != 2 * z.trials || nef != 5 + 3 * n_pairs || nei != 11 + n_pairs ||
      groups < 1 || batch % groups != 0)
    return ffi::Error::InvalidArgument("hcce env step: env buffers do not match the protocol");
  const int64_t per_group = batch / groups;
  auto copy = [](auto* out, const auto* in, int64_t n) {
    if (out != in) std::memcpy(out, in, sizeof(*in) * n);
  };
  copy(env_f->typed_data(), env_f_in.typed_data(), batch * nef);
  copy(env_i->typed_data(), env_i_in.typed_data(), batch * nei);
  copy(acc_f->typed_data(), acc_f_in.typed_data(), batch * naf);
  copy(acc_i->typed_data(), acc_i_in.typed_data(), batch * nai);
  for (int64_t b = 0; b < batch; ++b)
    robot_step(k, acts.typed_data() + b * n_act, lesion.typed_data()[b * n_agents + z.motor_agent],
               schedule.typed_data() + b * n_pairs, noise.typed_data() + (b / per_group) * kObs,
               env_f->typed_data() + b * nef, env_i->typed_data() + b * nei,
               acc_f->typed_data() + b * naf, acc_i->typed_data() + b * nai,
               obs->typed_data() + b * kObs, trace->typed_data() + b * kTrace);
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(HcceEnvStep, EnvStepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Attr<ffi::Span<const float>>("world")
                                  .Attr<ffi::Span<const int64_t>>("sizes")
                                  .Attr<ffi::Span<const float>>("readout"));
