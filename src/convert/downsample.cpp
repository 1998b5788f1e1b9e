// The converter's downsampling: the 2x2x2 mean and maximum row kernels and LevelBuilder's band of
// the next level's slices.
#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>

#include "convert/level_builder.hpp"

namespace sparsecast::convert_detail {

namespace {

// Mean of eight voxels, rounded to nearest (half away from zero, as std::lround) for integers.
template <typename T>
inline T mean8(int32_t sum) {
  if constexpr (std::is_signed_v<T>)
    return T(sum >= 0 ? (sum + 4) >> 3 : -((4 - sum) >> 3));
  else
    return T((sum + 4) >> 3);
}

// One output row of the 2x2x2 mean: rows y0, y1 of slices a and b (equal where clamped).
template <typename T>
void downsample_row(const T* a0, const T* a1, const T* b0, const T* b1, uint32_t width, T* out, uint32_t out_width) {
  const uint32_t pairs = width / 2;  // outputs with two distinct x inputs
  if constexpr (std::is_floating_point_v<T>) {
    // Summed in double in a fixed order: the result does not depend on vectorisation.
    for (uint32_t i = 0; i < out_width; ++i) {
      const uint32_t x0 = 2 * i, x1 = i < pairs ? x0 + 1 : x0;
      double sum = 0;
      for (const T* r : {a0, a1, b0, b1}) {
        sum += double(r[x0]);
        sum += double(r[x1]);
      }
      out[i] = T(sum / 8.0);
    }
  } else {
    // Two passes the vectoriser handles: the vertical sum of the four rows, then pairs along x.
    // For 8-bit voxels the sums (at most 8 x 255) fit 16 bits, which halves the column's memory
    // traffic against 32 bits (the column pass was half of the band's downsampling time).
    using Sum = std::conditional_t<std::is_same_v<T, uint8_t>, uint16_t, int32_t>;
    uint32_t i = 0;
    if constexpr (std::is_same_v<T, uint8_t>) {
      static_assert(std::endian::native == std::endian::little, "the lanes below assume little-endian bytes");
      // 8-bit: 16 input bytes of each row per step, read as eight 16-bit lanes; the low and the
      // high byte of a lane are the voxel pair (x = 2i, 2i + 1), so (lane & 0xff) + (lane >> 8)
      // is the pair's sum, and four rows give the eight-voxel sums, at most 2040, in 16 bits.
      typedef uint16_t V __attribute__((vector_size(16)));
      for (; i + 8 <= pairs; i += 8) {
        V sum = V{} + 4;  // rounding: (sum + 4) >> 3, as mean8
        for (const T* r : {a0, a1, b0, b1}) {
          V v;
          std::memcpy(&v, r + 2 * i, sizeof v);
          sum += (v & 0xff) + (v >> 8);
        }
        sum >>= 3;
        typedef uint8_t Bytes8 __attribute__((vector_size(8)));
        const Bytes8 means = __builtin_convertvector(sum, Bytes8);  // <= 255: exact
        std::memcpy(out + i, &means, sizeof means);
      }
    }
    thread_local std::vector<Sum> column;
    column.resize(width);
    Sum* c = column.data();
    for (uint32_t x = 2 * i; x < width; ++x) c[x] = Sum(Sum(a0[x]) + Sum(a1[x]) + Sum(b0[x]) + Sum(b1[x]));
    for (; i < pairs; ++i) out[i] = mean8<T>(int32_t(c[2 * i]) + int32_t(c[2 * i + 1]));
    if (pairs < out_width) out[pairs] = mean8<T>(2 * int32_t(c[2 * pairs]));  // odd width: clamped onto itself
  }
}

// One output row of the 2x2x2 maximum (arguments as downsample_row). Floats: NaN if any of the
// eight is NaN, as the mean would be, so that the coarse level keeps the fine one's NaN rule.
template <typename T>
void downsample_row_max(const T* a0, const T* a1, const T* b0, const T* b1, uint32_t width, T* out,
                        uint32_t out_width) {
  const uint32_t pairs = width / 2;
  for (uint32_t i = 0; i < out_width; ++i) {
    const uint32_t x0 = 2 * i, x1 = i < pairs ? x0 + 1 : x0;
    T m = a0[x0];
    bool nan = false;
    for (const T* r : {a0, a1, b0, b1})
      for (const uint32_t x : {x0, x1}) {
        const T v = r[x];
        if constexpr (std::is_floating_point_v<T>) nan = nan || v != v;
        m = v > m ? v : m;
      }
    if constexpr (std::is_floating_point_v<T>)
      out[i] = nan ? std::numeric_limits<T>::quiet_NaN() : m;
    else
      out[i] = m;
  }
}

}  // namespace

// Level l + 1 voxel = mean (or, with --pyramid max, maximum) of the 2x2x2 voxels of level l,
// indices clamped to the level; a uniform run's mean and maximum are its value. The
// slab starts at an even z (a multiple of the brick depth); only the level's last slab can
// have an odd count, and its last slice pairs with itself. This band makes the child rows j
// with 2j in the band (brick heights are even).
template <typename T>
void LevelBuilder::downsample_band_as(const Slab& s, uint32_t band) {
  uint32_t ry0, ry1;
  band_rows(band, ry0, ry1);
  const uint32_t child_count = (s.count + 1) / 2, slot0 = s.z0 / 2 - child_filled_z0_;
  const uint32_t j0 = ry0 / 2, j1 = std::min(child_dims_[1], (ry1 + 1) / 2);
  for (uint32_t k = 0; k < child_count; ++k) {
    const uint32_t za = s.z0 + 2 * k, zb = s.z0 + std::min(2 * k + 1, s.count - 1);
    T* out = as<T>(child_slab_->data() + size_t(slot0 + k) * child_slice_bytes_);
    for (uint32_t j = j0; j < j1; ++j) {
      const uint32_t ya = 2 * j, yb = std::min(2 * j + 1, dims_[1] - 1);
      const T *a0 = as<T>(s.row(za, ya)), *a1 = as<T>(s.row(za, yb));
      const T *b0 = as<T>(s.row(zb, ya)), *b1 = as<T>(s.row(zb, yb));
      T* row = out + size_t(j) * child_dims_[0];
      // x0 is even (a multiple of the brick width); only the level's last run can have an odd
      // width, and its last output then pairs a voxel with itself, as at the level's edge.
      for_brick_runs<T>(
          band,
          [&](uint32_t x0, uint32_t x1) {
            if (ws_.pyramid == scv::PyramidReduction::Max)
              downsample_row_max(a0 + x0, a1 + x0, b0 + x0, b1 + x0, x1 - x0, row + x0 / 2,
                                 (x1 + 1) / 2 - x0 / 2);
            else
              downsample_row(a0 + x0, a1 + x0, b0 + x0, b1 + x0, x1 - x0, row + x0 / 2,
                             (x1 + 1) / 2 - x0 / 2);
          },
          [&](uint32_t x0, uint32_t x1, T v) { std::fill(row + x0 / 2, row + (x1 + 1) / 2, v); });
    }
  }
}

void LevelBuilder::downsample_band(const Slab& s, uint32_t band) {
  scv::visit_voxel_type(type_, [&](auto tag) { downsample_band_as<decltype(tag)>(s, band); });
}

}  // namespace sparsecast::convert_detail
