#pragma once
// The converter's range kernels: finite min/max of voxel runs and rows, typed loops written for
// the vectoriser (the files that include this are built with -O3, see CMakeLists.txt).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

namespace sparsecast::convert_detail {

inline constexpr double kInf = std::numeric_limits<double>::infinity();

// Finite-value range of a run of voxels and whether any voxel is non-finite. An empty finite
// range (every voxel non-finite) is lo = +inf, hi = -inf.
struct Range {
  double lo = kInf, hi = -kInf;
  bool non_finite = false;
  void merge(const Range& r) {
    lo = std::min(lo, r.lo);
    hi = std::max(hi, r.hi);
    non_finite |= r.non_finite;
  }
  double min() const { return non_finite ? -kInf : lo; }
  double max() const { return non_finite ? kInf : hi; }
};

// Voxel buffers are byte vectors whose voxel offsets are multiples of sizeof(T) (new[] aligns to
// at least 16), so they are read and written as T arrays.
template <typename T>
const T* as(const uint8_t* p) {
  return reinterpret_cast<const T*>(p);
}
template <typename T>
T* as(uint8_t* p) {
  return reinterpret_cast<T*>(p);
}

// False for NaN and +-Inf; unlike std::isfinite it compiles to vector compares.
template <typename T>
inline bool finite(T v) {
  if constexpr (std::is_floating_point_v<T>)
    return std::fabs(v) <= std::numeric_limits<T>::max();
  else
    return true;
}

template <typename T>
Range range_of(const T* p, size_t n) {
  T lo = std::numeric_limits<T>::max(), hi = std::numeric_limits<T>::lowest();
  bool non_finite = false;
  if constexpr (std::is_floating_point_v<T>) {
    for (size_t i = 0; i < n; ++i) {
      const T v = p[i];
      const bool ok = finite(v);
      non_finite |= !ok;
      lo = ok && v < lo ? v : lo;
      hi = ok && v > hi ? v : hi;
    }
  } else {
    for (size_t i = 0; i < n; ++i) {
      lo = std::min(lo, p[i]);
      hi = std::max(hi, p[i]);
    }
  }
  Range r;
  r.non_finite = non_finite;
  if (lo <= hi) r.lo = double(lo), r.hi = double(hi);  // else no finite voxel: the empty range
  return r;
}

// Element-wise lo = min(lo, p), hi = max(hi, p); a non-finite voxel makes its element
// (-inf, +inf) for good, which is the summary rule of formats/scv.md.
template <typename T>
void accumulate(const T* p, size_t n, T* lo, T* hi) {
  if constexpr (std::is_floating_point_v<T>) {
    constexpr T inf = std::numeric_limits<T>::infinity();
    for (size_t i = 0; i < n; ++i) {
      const T v = p[i];
      const bool ok = finite(v);
      lo[i] = ok ? (v < lo[i] ? v : lo[i]) : -inf;
      hi[i] = ok ? (v > hi[i] ? v : hi[i]) : inf;
    }
  } else {
    for (size_t i = 0; i < n; ++i) {
      lo[i] = std::min(lo[i], p[i]);
      hi[i] = std::max(hi[i], p[i]);
    }
  }
}

// lo/hi = element-wise min/max of lo/hi and `count` rows of n voxels, with accumulate()'s rule
// for non-finite voxels. For integers, blocked over x in strips of four 16-byte vectors (GCC/Clang
// vector extensions; SSE2 on x86-64) so that the running min/max stay in registers while every
// row streams past once; row at a time, they were loaded and stored again for each row.
template <typename T>
void reduce_rows(const T* const* rows, size_t count, size_t n, T* lo, T* hi) {
  size_t x = 0;
  if constexpr (std::is_integral_v<T>) {
    typedef T V __attribute__((vector_size(16)));
    constexpr size_t kLanes = 16 / sizeof(T), kVectors = 4, kStrip = kLanes * kVectors;
    for (; x + kStrip <= n; x += kStrip) {
      V l[kVectors], h[kVectors];
      std::memcpy(l, lo + x, sizeof l);
      std::memcpy(h, hi + x, sizeof h);
      for (size_t r = 0; r < count; ++r)
        for (size_t k = 0; k < kVectors; ++k) {
          V v;
          std::memcpy(&v, rows[r] + x + k * kLanes, sizeof v);
          l[k] = v < l[k] ? v : l[k];
          h[k] = v > h[k] ? v : h[k];
        }
      std::memcpy(lo + x, l, sizeof l);
      std::memcpy(hi + x, h, sizeof h);
    }
  }
  for (size_t r = 0; r < count && x < n; ++r) accumulate(rows[r] + x, n - x, lo + x, hi + x);
}

// w[x] = min (or max) of v[x .. x + 3], for x + 3 < n: two passes of pairwise min/max over
// shifted rows, which the compiler vectorises. A block's x span [x0, x1] (5 or 6 voxels with its
// apron, up to 8 for the last block) is then covered by windows at x0, x0 + 4, ... and x1 - 3
// (overlap does no harm to a min or max): two loads per block instead of a scalar loop over
// every voxel of the span, which was a fifth of the band work.
template <typename T, bool kMax>
void windows_of_four(const T* v, size_t n, T* w) {
  if (n < 4) return;
  for (size_t x = 0; x + 1 < n; ++x) w[x] = kMax ? std::max(v[x], v[x + 1]) : std::min(v[x], v[x + 1]);
  for (size_t x = 0; x + 3 < n; ++x) w[x] = kMax ? std::max(w[x], w[x + 2]) : std::min(w[x], w[x + 2]);
}

}  // namespace sparsecast::convert_detail
