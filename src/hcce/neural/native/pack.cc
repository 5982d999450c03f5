// The native kernel's packing of one agent, as an XLA FFI handler: the tile layout that
// hcce.neural.native.step documents (per row and set its live columns first, the rows tiled by
// live count, a tile's slots read first, the group path's union of a group's live synapses),
// computed per assembly in one pass over its rows instead of XLA's gathers and scatters over
// the whole batch.
//
// It computes what step.py's native_params_reference computes, array for array: integer
// arithmetic, comparisons and copies of the coefficients, so the same bits on every machine
// (tested against the reference). One float product is part of it, the group path's weighed
// slot count, written as the reference's float32 operations.
//
// Inputs: the agent's six coefficient blocks [B, n_target, n_source] (sets A, E, I onto E,
// then onto I) and each assembly's update form per set [B, 6] (2 covariance tanh, 1
// soft-bounded, 0 plain). Results: the agent's region of the packed constants and columns
// [B, region] (region = rows * n_pre), its slots (each dense tile slot's place in the packed
// buffers of the whole batch, flattened) [B, region], its counts [B, 3 tiles], whether each
// assembly's group takes the group path [B], and the row each tile position holds [B, rows].
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

struct Shape {
  int64_t n_e, n_i, n_a, v, rows_e, rows, n_pre, tiles, region;
  int64_t cut[4];
};

// One assembly's rows in original order: dense coefficients, per row and set the columns
// live first (ascending) then the others (ascending), the live counts, the tile order of the
// rows and each tile's count per set.
struct Rows {
  std::vector<float> dense;     // [rows][n_pre]
  std::vector<int32_t> index;   // [rows][n_pre]: the column at each position of the row
  std::vector<int32_t> live;    // [rows][3]
  std::vector<int32_t> order;   // [rows]: the row at each tile position
  std::vector<int32_t> tile_max;  // [tiles][3]
};

void read_rows(const Shape& z, const float* const* blocks, int64_t b, bool sort_rows, Rows& r) {
  r.dense.assign(z.rows * z.n_pre, 0.0f);
  r.index.resize(z.rows * z.n_pre);
  r.live.assign(z.rows * 3, 0);
  r.order.resize(z.rows);
  r.tile_max.assign(z.tiles * 3, 0);
  for (int64_t row = 0; row < z.rows; ++row) {
    const bool top = row < z.rows_e;
    const int64_t local = top ? row : row - z.rows_e, n_target = top ? z.n_e : z.n_i;
    float* out = r.dense.data() + row * z.n_pre;
    if (local < n_target)
      for (int s = 0; s < 3; ++s) {
        const int64_t n_src = z.cut[s + 1] - z.cut[s];
        const float* in = blocks[(top ? 0 : 3) + s] + (b * n_target + local) * n_src;
        std::copy(in, in + n_src, out + z.cut[s]);
      }
    int32_t* idx = r.index.data() + row * z.n_pre;
    for (int s = 0; s < 3; ++s) {
      int64_t at = z.cut[s];
      for (int64_t j = z.cut[s]; j < z.cut[s + 1]; ++j)
        if (out[j] != 0.0f) idx[at++] = static_cast<int32_t>(j);
      r.live[row * 3 + s] = static_cast<int32_t>(at - z.cut[s]);
      for (int64_t j = z.cut[s]; j < z.cut[s + 1]; ++j)
        if (!(out[j] != 0.0f)) idx[at++] = static_cast<int32_t>(j);
    }
  }
  std::iota(r.order.begin(), r.order.end(), 0);
  if (sort_rows) {
    // E rows, then I rows, each by live count descending, ties in row order.
    auto total = [&r](int32_t row) { return r.live[row * 3] + r.live[row * 3 + 1] + r.live[row * 3 + 2]; };
    auto more = [&total](int32_t a, int32_t c) { return total(a) > total(c); };
    std::stable_sort(r.order.begin(), r.order.begin() + z.rows_e, more);
    std::stable_sort(r.order.begin() + z.rows_e, r.order.end(), more);
  }
  for (int64_t t = 0; t < z.tiles; ++t)
    for (int64_t l = 0; l < z.v; ++l)
      for (int s = 0; s < 3; ++s) {
        int32_t& m = r.tile_max[t * 3 + s];
        m = std::max(m, r.live[r.order[t * z.v + l] * 3 + s]);
      }
}

struct Out {
  float* consts;
  int16_t* cols;
  int32_t* slots;
  int32_t* counts;
  int32_t* modes;
  int16_t* rows;
  int64_t w_off, n_weights;
};

inline int set_of(const Shape& z, int64_t k) { return k < z.cut[1] ? 0 : k < z.cut[2] ? 1 : 2; }

// Tile path: the dense tile slots (tile, slot, lane) that the kernel reads first, in order,
// then the others, within the assembly's own region.
void place_tiles(const Shape& z, const Rows& r, int64_t b, const Out& o) {
  auto reads = [&](int64_t t, int64_t k) {
    const int s = set_of(z, k);
    return k - z.cut[s] < r.tile_max[t * 3 + s];
  };
  int64_t n_read = 0;
  for (int64_t t = 0; t < z.tiles; ++t)
    for (int64_t k = 0; k < z.n_pre; ++k)
      if (reads(t, k)) n_read += z.v;
  int64_t kept = 0, rest = n_read;
  float* consts = o.consts + b * z.region;
  int16_t* cols = o.cols + b * z.region;
  int32_t* slots = o.slots + b * z.region;
  const int64_t base = b * o.n_weights + o.w_off;
  for (int64_t t = 0; t < z.tiles; ++t)
    for (int64_t k = 0; k < z.n_pre; ++k) {
      const bool read = reads(t, k);
      for (int64_t l = 0; l < z.v; ++l) {
        const int64_t p = (t * z.n_pre + k) * z.v + l;
        const int32_t row = r.order[t * z.v + l];
        const int32_t col = r.index[row * z.n_pre + k];
        const int64_t at = read ? kept++ : rest++;
        consts[at] = r.dense[row * z.n_pre + col];
        cols[at] = static_cast<int16_t>(col);
        slots[p] = static_cast<int32_t>(base + at);
      }
    }
  std::copy(r.tile_max.begin(), r.tile_max.end(), o.counts + b * z.tiles * 3);
  o.modes[b] = 0;
  for (int64_t row = 0; row < z.rows; ++row) o.rows[b * z.rows + row] = static_cast<int16_t>(r.order[row]);
}

// Group path for the V assemblies from `first` on: one vector slot per (row, column) pair
// that some lane has live, rows in order, sets in order, columns ascending, the other pairs
// after them; lane l of slot u at float u V + l of the group's regions one after the other.
void place_group(const Shape& z, std::vector<Rows>& lanes, const std::vector<uint8_t>& any,
                 int64_t first, const Out& o) {
  const int64_t pairs = z.rows * z.n_pre;
  std::vector<int32_t> rank(pairs);
  int64_t kept = 0, rest = 0;
  for (int64_t q = 0; q < pairs; ++q) rest += any[q];
  for (int64_t q = 0; q < pairs; ++q) rank[q] = static_cast<int32_t>(any[q] ? kept++ : rest++);
  // the group's per-row counts, spread over its lanes' count slots (3 tiles each)
  std::vector<int32_t> per_row(z.rows * 3, 0);
  for (int64_t row = 0; row < z.rows; ++row)
    for (int64_t j = 0; j < z.n_pre; ++j) per_row[row * 3 + set_of(z, j)] += any[row * z.n_pre + j];
  for (int64_t l = 0; l < z.v; ++l) {
    const int64_t b = first + l;
    const Rows& r = lanes[l];
    for (int64_t t = 0; t < z.tiles; ++t)
      for (int64_t k = 0; k < z.n_pre; ++k)
        for (int64_t ll = 0; ll < z.v; ++ll) {
          const int64_t p = (t * z.n_pre + k) * z.v + ll;
          const int64_t row = t * z.v + ll;
          const int32_t col = r.index[row * z.n_pre + k];
          const int64_t flat = static_cast<int64_t>(rank[row * z.n_pre + col]) * z.v + l;
          const int64_t owner = first + flat / z.region, offset = flat % z.region;
          o.consts[owner * z.region + offset] = r.dense[row * z.n_pre + col];
          o.cols[owner * z.region + offset] = static_cast<int16_t>(col);
          o.slots[b * z.region + p] = static_cast<int32_t>(owner * o.n_weights + o.w_off + offset);
        }
    std::copy(per_row.begin() + l * z.tiles * 3, per_row.begin() + (l + 1) * z.tiles * 3,
              o.counts + b * z.tiles * 3);
    o.modes[b] = 1;
    for (int64_t row = 0; row < z.rows; ++row) o.rows[b * z.rows + row] = static_cast<int16_t>(row);
  }
}

ffi::Error PackImpl(ffi::Buffer<ffi::F32> c0, ffi::Buffer<ffi::F32> c1, ffi::Buffer<ffi::F32> c2,
                    ffi::Buffer<ffi::F32> c3, ffi::Buffer<ffi::F32> c4, ffi::Buffer<ffi::F32> c5,
                    ffi::Buffer<ffi::S32> kinds, ffi::ResultBuffer<ffi::F32> consts,
                    ffi::ResultBuffer<ffi::S16> cols, ffi::ResultBuffer<ffi::S32> slots,
                    ffi::ResultBuffer<ffi::S32> counts, ffi::ResultBuffer<ffi::S32> modes,
                    ffi::ResultBuffer<ffi::S16> rows, int64_t vector, int64_t sort_rows,
                    int64_t full, int64_t w_off, int64_t n_weights, float cost) {
  Shape z;
  const int64_t batch = c0.dimensions()[0];
  z.n_e = c0.dimensions()[1], z.n_i = c3.dimensions()[1], z.n_a = c0.dimensions()[2];
  z.v = vector;
  if (z.v < 1 || full % z.v != 0 || full > batch || c1.dimensions()[2] != z.n_e ||
      c2.dimensions()[2] != z.n_i || kinds.dimensions()[1] != 6)
    return ffi::Error::InvalidArgument("hcce pack: blocks do not match one agent");
  z.rows_e = (z.n_e + z.v - 1) / z.v * z.v;
  z.rows = z.rows_e + (z.n_i + z.v - 1) / z.v * z.v;
  z.n_pre = z.n_a + z.n_e + z.n_i;
  z.tiles = z.rows / z.v;
  z.region = z.rows * z.n_pre;
  z.cut[0] = 0, z.cut[1] = z.n_a, z.cut[2] = z.n_a + z.n_e, z.cut[3] = z.n_pre;
  const float* blocks[6] = {c0.typed_data(), c1.typed_data(), c2.typed_data(),
                            c3.typed_data(), c4.typed_data(), c5.typed_data()};
  const Out o{consts->typed_data(), cols->typed_data(), slots->typed_data(),
              counts->typed_data(), modes->typed_data(), rows->typed_data(), w_off, n_weights};
  const int32_t* kind = kinds.typed_data();
  std::vector<Rows> lanes(z.v);
  std::vector<uint8_t> any;
  for (int64_t first = 0; first < full; first += z.v) {
    any.assign(z.rows * z.n_pre, 0);
    int64_t tile_slots = 0;
    bool same_forms = true;
    for (int64_t l = 0; l < z.v; ++l) {
      Rows& r = lanes[l];
      read_rows(z, blocks, first + l, sort_rows != 0, r);
      for (size_t q = 0; q < r.dense.size(); ++q) any[q] |= r.dense[q] != 0.0f;
      for (int32_t m : r.tile_max) tile_slots += m;
      for (int s = 0; s < 6; ++s) same_forms &= kind[(first + l) * 6 + s] == kind[first * 6 + s];
    }
    int64_t union_slots = 0;
    for (uint8_t a : any) union_slots += a;
    // The reference's float32 arithmetic: the int32 count times the weight, against the
    // tiles' count, both as float32.
    const bool cheaper = static_cast<float>(union_slots) * cost < static_cast<float>(tile_slots);
    if (same_forms && cheaper) {
      for (int64_t l = 0; l < z.v; ++l) {  // the group path reads the rows in row order
        std::iota(lanes[l].order.begin(), lanes[l].order.end(), 0);
      }
      place_group(z, lanes, any, first, o);
    } else {
      for (int64_t l = 0; l < z.v; ++l) place_tiles(z, lanes[l], first + l, o);
    }
  }
  Rows r;
  for (int64_t b = full; b < batch; ++b) {
    read_rows(z, blocks, b, sort_rows != 0, r);
    place_tiles(z, r, b, o);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(HccePack, PackImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()  // coefficients A -> E
                                  .Arg<ffi::Buffer<ffi::F32>>()  // E -> E
                                  .Arg<ffi::Buffer<ffi::F32>>()  // I -> E
                                  .Arg<ffi::Buffer<ffi::F32>>()  // A -> I
                                  .Arg<ffi::Buffer<ffi::F32>>()  // E -> I
                                  .Arg<ffi::Buffer<ffi::F32>>()  // I -> I
                                  .Arg<ffi::Buffer<ffi::S32>>()  // update form per set
                                  .Ret<ffi::Buffer<ffi::F32>>()  // consts region
                                  .Ret<ffi::Buffer<ffi::S16>>()  // cols region
                                  .Ret<ffi::Buffer<ffi::S32>>()  // slots region
                                  .Ret<ffi::Buffer<ffi::S32>>()  // counts
                                  .Ret<ffi::Buffer<ffi::S32>>()  // modes
                                  .Ret<ffi::Buffer<ffi::S16>>()  // rows
                                  .Attr<int64_t>("vector")
                                  .Attr<int64_t>("sort_rows")
                                  .Attr<int64_t>("full")
                                  .Attr<int64_t>("w_off")
                                  .Attr<int64_t>("n_weights")
                                  .Attr<float>("cost"));
