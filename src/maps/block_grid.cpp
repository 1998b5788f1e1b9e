#include "maps/block_grid.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "util/error.hpp"
#include "util/huge_pages.hpp"
#include "shared_types.h"

namespace sparsecast {

void BlockGrid::apron_range(int axis, uint32_t b, uint32_t& first, uint32_t& last, uint32_t apron) const {
  const uint32_t d = volume[axis];
  first = b * block <= apron ? 0 : b * block - apron;
  last = b + 1 == map[axis] ? d - 1 : std::min<uint32_t>(d - 1, (b + 1) * block + apron - 1);
}

BlockGrid make_block_grid(const Dims& volume, unsigned block_size) {
  if (block_size != 1 && block_size != 2 && block_size != 4 && block_size != 8 && block_size != 16)
    throw Error("block size must be 1, 2, 4, 8 or 16 (got " + std::to_string(block_size) + ")");
  BlockGrid g;
  g.block = block_size;
  g.volume = volume;
  for (int a = 0; a < 3; ++a) g.map[a] = std::max<uint32_t>(1, volume[a] / block_size);
  return g;
}

unsigned auto_dense_block_size(const Dims& volume, bool cpu_device, bool skipping) {
  if (!cpu_device || !skipping) return 4;
  for (unsigned b : {1u, 2u}) {
    const BlockGrid g = make_block_grid(volume, b);
    // The 8 octant maps are stacked along z in one image (SkipMaps::build_octants), so that
    // anisotropic skipping (the default there, or a later switch in the viewer) fits lavapipe's 4096.
    if (g.block_count() <= kMaxAutoBlocks && 8 * g.map[2] <= 4096) return b;
  }
  return 4;
}

uint32_t pack_block_range(double min_raw, double max_raw, const ValueMapping& m) {
  const double scale = shader::kBlockValueLevels / (m.hi - m.lo);
  // Clamped so that NaN (a forged block summary) never reaches the integer conversion, where it
  // is undefined: NaN widens the range to everything, which only makes skipping more cautious.
  // For every other value this is std::clamp to [0, 65535].
  double qmin = std::floor((min_raw - m.lo) * scale), qmax = std::ceil((max_raw - m.lo) * scale);
  qmin = qmin >= 0.0 ? std::min(qmin, 65535.0) : 0.0;
  qmax = qmax <= 65535.0 ? std::max(qmax, 0.0) : 65535.0;
  return uint32_t(qmin) | (uint32_t(qmax) << 16);
}

namespace {

// compute_block_ranges for voxels of type T, separably: per block row of z, each slice of its
// apron is reduced along x (the blocks' x aprons), then along y, into the blocks' running min and
// max. Every voxel is read (2 + B) / B times (3 for B = 1) rather than ((2 + B) / B)^3 (27). The
// values of every voxel type are exact in float, and min/max of exact values is exact, so the
// ranges equal the direct loops' bit for bit.
template <class T>
void block_ranges_of(const uint8_t* bytes, const BlockGrid& grid, const ValueMapping& mapping,
                     std::vector<uint32_t>& ranges) {
  const Dims& d = grid.volume;
  const uint32_t mx = grid.map[0], my = grid.map[1];
  std::vector<uint32_t> x0(mx), x1(mx), y0(my), y1(my);
  for (uint32_t b = 0; b < mx; ++b) grid.apron_range(0, b, x0[b], x1[b]);
  for (uint32_t b = 0; b < my; ++b) grid.apron_range(1, b, y0[b], y1[b]);
  const auto value = [&](size_t index) {
    T v;
    std::memcpy(&v, bytes + index * sizeof(T), sizeof(T));
    return float(v);
  };
  struct Scratch {
    std::vector<float> values, row_lo, row_hi, lo, hi;
  };
  // One set of rows per thread, not per task: fresh megabytes per task cost page faults.
  tbb::enumerable_thread_specific<Scratch> scratch([&] {
    return Scratch{std::vector<float>(d[0]), std::vector<float>(size_t(mx) * d[1]), std::vector<float>(size_t(mx) * d[1]),
                   std::vector<float>(size_t(mx) * my), std::vector<float>(size_t(mx) * my)};
  });
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, grid.map[2]), [&](const tbb::blocked_range<uint32_t>& r) {
    const float inf = std::numeric_limits<float>::infinity();
    auto& [values, row_lo, row_hi, lo, hi] = scratch.local();
    for (uint32_t bz = r.begin(); bz != r.end(); ++bz) {
      uint32_t z0, z1;
      grid.apron_range(2, bz, z0, z1);
      std::fill(lo.begin(), lo.end(), inf);
      std::fill(hi.begin(), hi.end(), -inf);
      for (uint32_t z = z0; z <= z1; ++z) {
        for (uint32_t y = 0; y < d[1]; ++y) {
          const size_t row = (size_t(z) * d[1] + y) * d[0];
          for (uint32_t x = 0; x < d[0]; ++x) values[x] = value(row + x);
          float* __restrict a = row_lo.data() + size_t(y) * mx;
          float* __restrict b = row_hi.data() + size_t(y) * mx;
          if (grid.block == 1) {  // the apron x - 1 .. x + 1, clamped: one vectorisable pass
            a[0] = b[0] = values[0];
            for (uint32_t x = 1; x < d[0]; ++x) {
              a[x] = std::min(values[x - 1], values[x]);
              b[x] = std::max(values[x - 1], values[x]);
            }
            for (uint32_t x = 0; x + 1 < d[0]; ++x) {
              a[x] = std::min(a[x], values[x + 1]);
              b[x] = std::max(b[x], values[x + 1]);
            }
          } else {
            for (uint32_t bx = 0; bx < mx; ++bx) {
              float u = inf, w = -inf;
              for (uint32_t x = x0[bx]; x <= x1[bx]; ++x) {
                u = std::min(u, values[x]);
                w = std::max(w, values[x]);
              }
              a[bx] = u;
              b[bx] = w;
            }
          }
        }
        for (uint32_t by = 0; by < my; ++by)
          for (uint32_t y = y0[by]; y <= y1[by]; ++y) {
            float* __restrict a = lo.data() + size_t(by) * mx;
            float* __restrict b = hi.data() + size_t(by) * mx;
            const float* __restrict ra = row_lo.data() + size_t(y) * mx;
            const float* __restrict rb = row_hi.data() + size_t(y) * mx;
            for (uint32_t bx = 0; bx < mx; ++bx) {
              a[bx] = std::min(a[bx], ra[bx]);
              b[bx] = std::max(b[bx], rb[bx]);
            }
          }
      }
      uint32_t* out = ranges.data() + size_t(bz) * mx * my;
      for (size_t i = 0; i < lo.size(); ++i) out[i] = pack_block_range(lo[i], hi[i], mapping);
    }
  });
}

}  // namespace

std::vector<uint32_t> compute_block_ranges(const DenseVolume& volume, const BlockGrid& grid,
                                           const ValueMapping& mapping) {
  if (grid.volume != volume.info.dims) throw Error("internal error: block grid of another volume");
  std::vector<uint32_t> ranges;
  assign_huge(ranges, grid.block_count(), 0u);
  const uint8_t* bytes = volume.data.data();
  switch (volume.info.type) {
    case VoxelType::UInt8: block_ranges_of<uint8_t>(bytes, grid, mapping, ranges); break;
    case VoxelType::UInt16: block_ranges_of<uint16_t>(bytes, grid, mapping, ranges); break;
    case VoxelType::Int16: block_ranges_of<int16_t>(bytes, grid, mapping, ranges); break;
    case VoxelType::Float32: block_ranges_of<float>(bytes, grid, mapping, ranges); break;
  }
  return ranges;
}

std::vector<uint32_t> opacity_prefix(const std::vector<float>& lut) {
  std::vector<uint32_t> prefix(shader::kLutSize + 1, 0);
  for (unsigned k = 0; k < shader::kLutSize; ++k) prefix[k + 1] = prefix[k] + (lut[4 * k + 3] > 0.0f);
  return prefix;
}

std::vector<uint32_t> skip_prefix(const std::vector<float>& lut, SkipRule rule) {
  if (rule.kind == SkipRule::Kind::Transparent) return opacity_prefix(lut);
  // Opaque (MinIp): the entries that are not fully opaque. A sample between two entries of
  // opacity 1 has transparency exactly 0 (raycast_common.glsl lookupTransparency).
  // AtLeast (Iso): the entries from first_entry on, whatever the table holds.
  std::vector<uint32_t> prefix(shader::kLutSize + 1, 0);
  for (unsigned k = 0; k < shader::kLutSize; ++k)
    prefix[k + 1] = prefix[k] + (rule.kind == SkipRule::Kind::Opaque ? lut[4 * k + 3] < 1.0f : k >= rule.first_entry);
  return prefix;
}

uint32_t range_table_index(uint32_t q, bool upper) {
  // Same float arithmetic as shaders/occupancy.comp.
  const float to_table = float(shader::kLutSize - 1u) / float(shader::kBlockValueLevels);
  const int k = int(std::floor(float(q) * to_table));
  return upper ? uint32_t(std::min(k + 2, int(shader::kLutSize) - 1)) : uint32_t(std::max(k - 1, 0));
}

bool range_occupied(uint32_t packed_range, const std::vector<uint32_t>& prefix) {
  const uint32_t qmin = packed_range & 0xffffu, qmax = packed_range >> 16;
  const uint32_t lo = range_table_index(qmin, false), hi = range_table_index(qmax, true);
  return qmin <= qmax && prefix[hi + 1] - prefix[lo] > 0;  // min > max: not resident
}

RangeTables range_tables(const std::vector<uint32_t>& prefix) {
  // range_occupied(min | max << 16) = min <= max && prefix[hi(max) + 1] - prefix[lo(min)] > 0,
  // where lo and hi depend on one 16-bit value each.
  constexpr uint32_t kLevels = shader::kBlockValueLevels + 1;
  RangeTables t{std::vector<uint32_t>(kLevels), std::vector<uint32_t>(kLevels)};
  for (uint32_t q = 0; q < kLevels; ++q) {
    t.at_min[q] = prefix[range_table_index(q, false)];
    t.at_max[q] = prefix[range_table_index(q, true) + 1];
  }
  return t;
}

void occupancy_map(const std::vector<uint32_t>& ranges, const std::vector<uint32_t>& prefix,
                   std::vector<uint8_t>& out) {
  if (prefix.size() != shader::kLutSize + 1) throw Error("internal error: opacity prefix of the wrong size");
  const RangeTables t = range_tables(prefix);
  const auto& at_min = t.at_min;
  const auto& at_max = t.at_max;
  out.resize(ranges.size());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, ranges.size(), 1 << 16), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t i = r.begin(); i < r.end(); ++i) {
      const uint32_t qmin = ranges[i] & 0xffffu, qmax = ranges[i] >> 16;
      out[i] = qmin <= qmax && at_max[qmax] > at_min[qmin] ? 0 : 1;  // min > max: not resident
    }
  });
}

void occupancy_map_channels(const std::vector<uint32_t>& ranges, const std::vector<uint32_t>& prefixes,
                            std::vector<uint8_t>& out, std::vector<uint8_t>* masks) {
  const size_t table = shader::kLutSize + 1;
  const size_t channels = prefixes.size() / table;
  if (channels == 0 || prefixes.size() % table != 0 || ranges.size() % channels != 0)
    throw Error("internal error: channel ranges or prefixes of the wrong size");
  if (channels == 1) return occupancy_map(ranges, prefixes, out);
  const size_t n = ranges.size() / channels;
  std::vector<RangeTables> tables;
  for (size_t c = 0; c < channels; ++c)
    tables.push_back(range_tables(std::vector<uint32_t>(prefixes.begin() + c * table, prefixes.begin() + (c + 1) * table)));
  out.resize(n);
  if (masks) masks->resize(n);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 16), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t i = r.begin(); i < r.end(); ++i) {
      bool resident = true;
      uint32_t mask = 0;
      for (size_t c = 0; c < channels; ++c) {
        const uint32_t range = ranges[c * n + i];
        const uint32_t qmin = range & 0xffffu, qmax = range >> 16;
        // kChannelAbsent: this channel's bricks are not bound here (a streamed channel that
        // needs none of them): it adds nothing, the other channels are drawn.
        if (range == shader::kChannelAbsent) continue;
        if (qmin > qmax) resident = false;  // a brick of this channel missing: no sample may read it
        else if (tables[c].at_max[qmax] > tables[c].at_min[qmin]) mask |= 1u << c;
      }
      out[i] = resident && mask != 0 ? 0 : 1;
      if (masks) (*masks)[i] = uint8_t(resident ? mask : 0u);
    }
  });
}

std::vector<uint8_t> occupancy_map(const std::vector<uint32_t>& ranges,
                                   const std::vector<uint32_t>& prefix) {
  std::vector<uint8_t> occ;
  occupancy_map(ranges, prefix, occ);
  return occ;
}


double occupied_block_fraction(const std::vector<uint8_t>& occupancy) {
  if (occupancy.empty()) return 0.0;
  return double(std::count(occupancy.begin(), occupancy.end(), uint8_t(0))) / double(occupancy.size());
}

std::vector<uint8_t> chebyshev_distance_brute_force(const std::vector<uint8_t>& occupancy,
                                                    const Dims& map) {
  std::vector<int> occupied;
  for (size_t i = 0; i < occupancy.size(); ++i)
    if (occupancy[i] == 0) occupied.push_back(int(i));
  std::vector<uint8_t> distance(occupancy.size(), shader::kMaxDistance);
  tbb::parallel_for(size_t(0), occupancy.size(), [&](size_t i) {
    const int x = int(i % map[0]), y = int(i / map[0] % map[1]), z = int(i / (size_t(map[0]) * map[1]));
    int best = int(shader::kMaxDistance);
    for (int o : occupied) {
      const int ox = int(o % map[0]), oy = int(o / map[0] % map[1]), oz = int(o / (map[0] * map[1]));
      best = std::min(best, std::max({std::abs(x - ox), std::abs(y - oy), std::abs(z - oz)}));
    }
    distance[i] = uint8_t(best);
  });
  return distance;
}

double occupied_voxel_fraction(const DenseVolume& volume, const std::vector<float>& lut,
                               const ValueMapping& m) {
  const size_t n = volume.info.voxel_count();
  const size_t nx = volume.info.dims[0], ny = volume.info.dims[1];
  const size_t occupied = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, n), size_t(0),
      [&](const tbb::blocked_range<size_t>& r, size_t acc) {
        for (size_t i = r.begin(); i < r.end(); ++i) {
          const double t = texel_value(volume.info.type, volume.raw(i % nx, i / nx % ny, i / (nx * ny)));
          const double x = std::clamp(t * m.scale + m.offset, 0.0, double(shader::kLutSize - 1));
          const unsigned k = std::min(unsigned(x), shader::kLutSize - 2);
          const double f = x - k;
          acc += lut[4 * k + 3] * (1.0 - f) + lut[4 * (k + 1) + 3] * f > 0.0;
        }
        return acc;
      },
      std::plus<>());
  return double(occupied) / double(n);
}

}  // namespace sparsecast
