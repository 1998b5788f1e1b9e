#include "maps/distance_map.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "shared_types.h"

namespace sparsecast {

namespace {

// col(x) = min(a(x), b(x)) for b, a row of the same length (no two of them overlap).
void min_into(uint8_t* __restrict col, const uint8_t* __restrict b, int n) {
  for (int x = 0; x < n; ++x) col[x] = std::min(col[x], b[x]);
}

// row(x) = min(row(x), min(col(x - 1), col(x), col(x + 1)) + 1), the +1 saturating at 255
// (255 stands for ">= 255": min and a saturating +1 commute with the clamp, so the clamped
// transform is exact). col has n + 2 entries, col[0] and col[n + 1] being 255 (outside).
void relax_row(uint8_t* __restrict row, const uint8_t* __restrict col, int n) {
  for (int x = 0; x < n; ++x) {
    const uint8_t m = std::min(std::min(col[x], col[x + 1]), col[x + 2]);
    row[x] = std::min(row[x], uint8_t(m + (m != 255)));
  }
}

// The same with the x offsets 0 and -s only (an octant's mask).
void relax_row_one_sided(uint8_t* __restrict row, const uint8_t* __restrict col, int n, int s) {
  const uint8_t* behind = col + 1 - s;  // behind[x] = col(x - s)
  for (int x = 0; x < n; ++x) {
    const uint8_t m = std::min(col[x + 1], behind[x]);
    row[x] = std::min(row[x], uint8_t(m + (m != 255)));
  }
}

// The in-row term of a sweep, D(x) = min(D(x), D(x - s) + 1) along the row, as a prefix
// minimum without a carried +1: forward D(x) = x + min over x' <= x of (D(x') - x'), backward
// D(x) = min over x' >= x of (D(x') + x') - x. The int16 lanes hold D - x' in [-4095, 255] and
// D + x' in [0, 4350] (rows are at most 4096 blocks), and the results lie in [0, 255] (each is at
// most D(x)). The SSE2 version takes 8 lanes at a time (3 shift-and-min steps and the carry
// from the lanes before); the scalar one is its definition.
void scan_row_scalar(uint8_t* row, int n, int s) {
  int run = 256;
  if (s > 0) {
    for (int x = 0; x < n; ++x) row[x] = uint8_t(run = std::min(int(row[x]), run + 1));
  } else {
    for (int x = n - 1; x >= 0; --x) row[x] = uint8_t(run = std::min(int(row[x]), run + 1));
  }
}

#if defined(__SSE2__)
void scan_row(uint8_t* row, int n, int s) {
  if (n < 16) return scan_row_scalar(row, n, s);
  const __m128i zero = _mm_setzero_si128();
  const __m128i inf = _mm_set1_epi16(0x7fff);
  const __m128i lane = _mm_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7);
  const int whole = n / 8 * 8;
  if (s > 0) {
    __m128i carry = inf;
    for (int x = 0; x < whole; x += 8) {
      const __m128i ramp = _mm_add_epi16(lane, _mm_set1_epi16(int16_t(x)));
      __m128i v = _mm_sub_epi16(_mm_unpacklo_epi8(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(row + x)), zero), ramp);
      // Lane i takes the minimum of lanes <= i; shifted-in lanes are +inf.
      v = _mm_min_epi16(v, _mm_or_si128(_mm_slli_si128(v, 2), _mm_srli_si128(inf, 14)));
      v = _mm_min_epi16(v, _mm_or_si128(_mm_slli_si128(v, 4), _mm_srli_si128(inf, 12)));
      v = _mm_min_epi16(v, _mm_or_si128(_mm_slli_si128(v, 8), _mm_srli_si128(inf, 8)));
      v = _mm_min_epi16(v, carry);
      carry = _mm_shufflehi_epi16(v, 0xff);
      carry = _mm_unpackhi_epi64(carry, carry);  // lane 7 in every lane
      _mm_storel_epi64(reinterpret_cast<__m128i*>(row + x), _mm_packus_epi16(_mm_add_epi16(v, ramp), zero));
    }
    int run = _mm_extract_epi16(carry, 0) == 0x7fff ? 256 : int(int16_t(_mm_extract_epi16(carry, 0))) + whole - 1;
    for (int x = whole; x < n; ++x) row[x] = uint8_t(run = std::min(int(row[x]), run + 1));
  } else {
    // From the end: the lanes of the last whole group of 8 first; the n % 8 blocks at the end
    // are done first by the scalar definition.
    int run = 256;
    for (int x = n - 1; x >= whole; --x) row[x] = uint8_t(run = std::min(int(row[x]), run + 1));
    __m128i carry = run == 256 ? inf : _mm_set1_epi16(int16_t(run + whole));  // D(whole) + whole
    for (int x = whole - 8; x >= 0; x -= 8) {
      const __m128i ramp = _mm_add_epi16(lane, _mm_set1_epi16(int16_t(x)));
      __m128i v = _mm_add_epi16(_mm_unpacklo_epi8(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(row + x)), zero), ramp);
      // Lane i takes the minimum of lanes >= i; shifted-in lanes are +inf.
      v = _mm_min_epi16(v, _mm_or_si128(_mm_srli_si128(v, 2), _mm_slli_si128(inf, 14)));
      v = _mm_min_epi16(v, _mm_or_si128(_mm_srli_si128(v, 4), _mm_slli_si128(inf, 12)));
      v = _mm_min_epi16(v, _mm_or_si128(_mm_srli_si128(v, 8), _mm_slli_si128(inf, 8)));
      v = _mm_min_epi16(v, carry);
      carry = _mm_shufflelo_epi16(v, 0x00);
      carry = _mm_unpacklo_epi64(carry, carry);  // lane 0 in every lane
      _mm_storel_epi64(reinterpret_cast<__m128i*>(row + x), _mm_packus_epi16(_mm_sub_epi16(v, ramp), zero));
    }
  }
}
#else
void scan_row(uint8_t* row, int n, int s) { scan_row_scalar(row, n, s); }
#endif

// One raster sweep over the grid in direction s (per axis +1: ascending, -1: descending; z, then
// y, then x), relaxing each block against the neighbours that come before it in that order:
// D(b) = min(D(b), 1 + min over them), saturating at 255. Two-sided (the chamfer's 3x3x3 half
// mask, 13 neighbours): the previous plane's 3x3 around b, the previous row's 3 and the
// previous block. One-sided (an octant's 2x2x2 mask, 7 neighbours): only offsets 0 or -s per
// axis. Per row, the neighbours in the previous plane and the previous row are final before
// the row starts, so their minimum is taken with whole-row loops that the compiler vectorises
// (uint8 min); only the in-row term D(x - s) + 1 is a sequential scan (scan_row).
void sweep(uint8_t* d, const Dims& map, const int s[3], bool one_sided, std::vector<uint8_t>& padded) {
  const int nx = int(map[0]), ny = int(map[1]), nz = int(map[2]);
  const size_t plane = size_t(nx) * ny;
  uint8_t* col = padded.data() + 1;  // padded[0] and padded[nx + 1] stay 255
  for (int k = 0; k < nz; ++k) {
    const int z = s[2] > 0 ? k : nz - 1 - k;
    const int zp = z - s[2];  // the previous plane in sweep order
    for (int j = 0; j < ny; ++j) {
      const int y = s[1] > 0 ? j : ny - 1 - j;
      uint8_t* row = d + size_t(z) * plane + size_t(y) * nx;
      // col(x) = min over the previous plane's rows (y - 1 .. y + 1, or y and y - s) and this
      // plane's previous row.
      std::fill(col, col + nx, uint8_t(shader::kMaxDistance));
      if (zp >= 0 && zp < nz) {
        const int y0 = one_sided ? std::min(y, y - s[1]) : y - 1, y1 = one_sided ? std::max(y, y - s[1]) : y + 1;
        for (int yy = std::max(y0, 0); yy <= std::min(y1, ny - 1); ++yy)
          min_into(col, d + size_t(zp) * plane + size_t(yy) * nx, nx);
      }
      if (y - s[1] >= 0 && y - s[1] < ny) min_into(col, row - ptrdiff_t(s[1]) * nx, nx);
      // The x offsets of those neighbours: -1, 0, +1, or 0 and -s.
      if (one_sided)
        relax_row_one_sided(row, padded.data(), nx, s[0]);
      else
        relax_row(row, padded.data(), nx);
      scan_row(row, nx, s[0]);  // the in-row neighbour
    }
  }
}

// D = 0 on occupied blocks (occupancy 0), 255 elsewhere.
void seed_distances(uint8_t* __restrict d, const uint8_t* __restrict occupancy, size_t n) {
  for (size_t i = 0; i < n; ++i) d[i] = occupancy[i] == 0 ? 0 : 255;
}

}  // namespace

// Why two sweeps are exact for the Chebyshev distance (Rosenfeld and Pfaltz's chamfer argument
// for the chessboard metric, here in 3D): each sweep relaxes D(b) against neighbours one step
// away (every one of the 26 steps has Chebyshev length 1), so D never drops below the true
// distance. Conversely, for an occupied o and any block p, a shortest path of max_j |p_j - o_j|
// steps exists whose steps in the forward half mask come first and in the backward half mask
// after, moving each coordinate monotonically from o to p (so it stays in the grid): the z steps
// (with any x, y offset) and the in-plane steps that increase y (with any x offset) or, at equal
// y, increase x, are forward; their mirrors are backward; a displacement is covered by taking
// the z steps and the y or x steps that go the way the forward mask allows first, then the rest.
// The forward sweep thus reaches the turning point with the length of the first part, and the
// backward sweep adds the second. tests: ChebyshevDistanceMapEqualsBruteForce (random grids).
void chebyshev_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map, std::vector<uint8_t>& d) {
  const size_t n = size_t(map[0]) * map[1] * map[2];
  if (occupancy.size() != n) throw Error("internal error: occupancy map of the wrong size");
  if (map[0] > 4096) throw Error("internal error: distance-map rows are at most 4096 blocks");
  d.resize(n);
  static_assert(shader::kMaxDistance == 255);
  seed_distances(d.data(), occupancy.data(), n);
  std::vector<uint8_t> padded(size_t{map[0]} + 2, uint8_t(shader::kMaxDistance));
  const int forward[3] = {1, 1, 1}, backward[3] = {-1, -1, -1};
  sweep(d.data(), map, forward, false, padded);
  sweep(d.data(), map, backward, false, padded);
}

std::vector<uint8_t> chebyshev_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map) {
  std::vector<uint8_t> d;
  chebyshev_distance_map(occupancy, map, d);
  return d;
}

// Octant o (ray direction signs, bit j set: negative along axis j): D_o(b) = min over occupied
// q with q_j - b_j of sign 0 or o_j on every axis of max_j |q_j - b_j|. Exact by one sweep: the
// recurrence D_o(b) = 0 if occupied, else 1 + min over e in {0, 1}^3 \ 0 of D_o(b + o e) holds
// because every such q other than b is one step nearer to b + o e for e_j = [q_j != b_j] (the
// axes at the maximum lose one, the others stay within it), and b + o e's octant lies in b's;
// a sweep in direction -o visits each b + o e before b.
void octant_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map, int octant, uint8_t* out) {
  const size_t n = size_t(map[0]) * map[1] * map[2];
  if (occupancy.size() != n) throw Error("internal error: occupancy map of the wrong size");
  if (map[0] > 4096) throw Error("internal error: distance-map rows are at most 4096 blocks");
  if (octant < 0 || octant > 7) throw Error("internal error: octant out of range");
  std::vector<uint8_t> padded(size_t{map[0]} + 2, uint8_t(shader::kMaxDistance));
  seed_distances(out, occupancy.data(), n);
  const int s[3] = {octant & 1 ? 1 : -1, octant & 2 ? 1 : -1, octant & 4 ? 1 : -1};  // -o
  sweep(out, map, s, true, padded);
}

// R(b) = 0 if b is occupied, else min(255, 1 + R(b + s e_axis)), R = 0 beyond the grid: one pass
// against the direction of travel s (whole rows or planes at a time along y and z, which the
// compiler vectorises; one scan per row along x).
void octant_column_runs(const std::vector<uint8_t>& occupancy, const Dims& map, int octant, int axis, uint8_t* out) {
  const size_t n = size_t(map[0]) * map[1] * map[2];
  if (occupancy.size() != n) throw Error("internal error: occupancy map of the wrong size");
  if (octant < 0 || octant > 7 || axis < 0 || axis > 2) throw Error("internal error: octant or axis out of range");
  const int s = (octant >> axis) & 1 ? -1 : 1;
  const uint8_t* occ = occupancy.data();
  const auto step = [](uint8_t o, uint8_t next) -> uint8_t {
    return o == 0 ? 0 : uint8_t(std::min<int>(int(next) + 1, shader::kMaxDistance));
  };
  const size_t nx = map[0], ny = map[1], nz = map[2], plane = nx * ny;
  if (axis == 0) {
    tbb::parallel_for(size_t(0), ny * nz, [&](size_t r) {
      const uint8_t* o = occ + r * nx;
      uint8_t* d = out + r * nx;
      uint8_t next = 0;
      for (size_t k = 0; k < nx; ++k) {
        const size_t x = s > 0 ? nx - 1 - k : k;
        next = d[x] = step(o[x], next);
      }
    });
    return;
  }
  // Along y or z: a row (y) or plane (z) at a time from the far end, each from the one after it.
  const size_t count = axis == 1 ? ny : nz, stride = axis == 1 ? nx : plane, outer = axis == 1 ? nz : 1;
  tbb::parallel_for(size_t(0), outer, [&](size_t z) {
    const size_t base = axis == 1 ? z * plane : 0;
    for (size_t k = 0; k < count; ++k) {
      const size_t c = s > 0 ? count - 1 - k : k;
      const uint8_t* o = occ + base + c * stride;
      uint8_t* d = out + base + c * stride;
      const bool edge = k == 0;
      const uint8_t* next = edge ? nullptr : (s > 0 ? d + stride : d - stride);
      for (size_t x = 0; x < stride; ++x) d[x] = step(o[x], edge ? 0 : next[x]);
    }
  });
}

void octant_distance_maps(const std::vector<uint8_t>& occupancy, const Dims& map, std::vector<uint8_t>& out) {
  const size_t n = size_t(map[0]) * map[1] * map[2];
  out.resize(8 * n);
  // One octant per task, each swept in place in its own n bytes of `out`.
  tbb::parallel_for(0, 8, [&](int octant) { octant_distance_map(occupancy, map, octant, out.data() + size_t(octant) * n); });
}

}  // namespace sparsecast
