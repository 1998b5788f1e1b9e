#include "maps/cell_map.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>

#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "shared_types.h"

namespace sparsecast {

bool cell_map_supported(VoxelType type) {
  return type == VoxelType::UInt8 || type == VoxelType::UInt16 || type == VoxelType::Int16;
}

namespace {

// The raw value stored as `code` (the voxel's bits; int16 codes are biased by 0x8000 so that
// codes and values are in the same order).
double code_value(VoxelType type, uint32_t code) {
  return type == VoxelType::Int16 ? double(int16_t(uint16_t(code ^ 0x8000u))) : double(code);
}

// lo[c]: the prefix count below the first table entry a range with minimum `code` can touch;
// hi[c]: the count up to the last entry a range with maximum `code` can touch (range_occupied's
// arithmetic on pack_block_range(v, v), whose quantisation is monotone). A cell is visible iff
// hi[max code] > lo[min code], which is range_occupied of its packed range.
struct CodeTables {
  std::vector<uint16_t> lo, hi;
};
CodeTables code_tables(VoxelType type, const ValueMapping& mapping, const std::vector<uint32_t>& prefix) {
  const RangeTables r = range_tables(prefix);
  const uint32_t codes = type == VoxelType::UInt8 ? 256u : 65536u;
  CodeTables t{std::vector<uint16_t>(codes), std::vector<uint16_t>(codes)};
  for (uint32_t c = 0; c < codes; ++c) {
    const double v = code_value(type, c);
    const uint32_t packed = pack_block_range(v, v, mapping);
    t.lo[c] = uint16_t(r.at_min[packed & 0xffffu]);
    t.hi[c] = uint16_t(r.at_max[packed >> 16]);
  }
  return t;
}

// The tables are non-decreasing in the code, so a cell's min(lo) and max(hi) over its corners
// are lo[min code] and hi[max code]: the corners' codes are reduced first (byte or word min/max
// over whole rows, which the compiler vectorises), then two table reads per cell.
template <typename Code>
void build(const DenseVolume& volume, const CodeTables& t, Code flip, std::vector<uint8_t>& out) {
  const Dims d = volume.info.dims;
  const Code* voxels = reinterpret_cast<const Code*>(volume.data.data());
  const size_t row = d[0], slice = size_t(d[0]) * d[1];
  tbb::parallel_for(uint32_t(0), d[2], [&](uint32_t z) {
    std::vector<Code> lo(d[0] + 1), hi(d[0] + 1);
    const uint32_t z1 = std::min(z + 1, d[2] - 1);
    for (uint32_t y = 0; y < d[1]; ++y) {
      const uint32_t y1 = std::min(y + 1, d[1] - 1);
      const Code* r00 = voxels + z * slice + y * row;
      const Code* r10 = voxels + z * slice + y1 * row;
      const Code* r01 = voxels + z1 * slice + y * row;
      const Code* r11 = voxels + z1 * slice + y1 * row;
      // The four corners (y, z) .. (y1, z1) of each column x (codes: int16 bits flipped so that
      // their order is the values'), then columns x and x + 1 (clamped: column d0 repeats d0 - 1).
      for (uint32_t x = 0; x < d[0]; ++x) {
        const Code a = Code(r00[x] ^ flip), b = Code(r10[x] ^ flip), e = Code(r01[x] ^ flip), f = Code(r11[x] ^ flip);
        lo[x] = std::min(std::min(a, b), std::min(e, f));
        hi[x] = std::max(std::max(a, b), std::max(e, f));
      }
      lo[d[0]] = lo[d[0] - 1];
      hi[d[0]] = hi[d[0] - 1];
      uint8_t* cells = out.data() + z * slice + y * row;
      for (uint32_t x = 0; x < d[0]; ++x) {
        const Code cmin = std::min(lo[x], lo[x + 1]), cmax = std::max(hi[x], hi[x + 1]);
        cells[x] = t.hi[cmax] > t.lo[cmin] ? 0 : 1;
      }
    }
  });
}

}  // namespace

void cell_occupancy(const DenseVolume& volume, const ValueMapping& mapping, const std::vector<uint32_t>& prefix,
                    std::vector<uint8_t>& out) {
  if (!cell_map_supported(volume.info.type)) throw Error("internal error: no cell map for float volumes");
  if (prefix.size() != shader::kLutSize + 1) throw Error("internal error: opacity prefix of the wrong size");
  const CodeTables t = code_tables(volume.info.type, mapping, prefix);
  out.resize(volume.info.voxel_count());
  if (volume.info.type == VoxelType::UInt8)
    build<uint8_t>(volume, t, uint8_t(0), out);
  else
    build<uint16_t>(volume, t, uint16_t(volume.info.type == VoxelType::Int16 ? 0x8000u : 0u), out);
}

void block_cell_masks(const std::vector<uint8_t>& cells, const Dims& d, const Dims& map, std::vector<uint32_t>& out) {
  out.assign(size_t(map[0]) * map[1] * map[2] * 4, 0);
  tbb::parallel_for(uint32_t(0), map[2], [&](uint32_t bz) {
    for (uint32_t by = 0; by < map[1]; ++by)
      for (uint32_t bx = 0; bx < map[0]; ++bx) {
        uint32_t* words = out.data() + ((size_t(bz) * map[1] + by) * map[0] + bx) * 4;
        for (uint32_t lz = 0; lz < 5; ++lz) {
          const int64_t z = int64_t(4 * bz) - 1 + lz;
          if (z < 0 || z >= d[2]) continue;
          for (uint32_t ly = 0; ly < 5; ++ly) {
            const int64_t y = int64_t(4 * by) - 1 + ly;
            if (y < 0 || y >= d[1]) continue;
            for (uint32_t lx = 0; lx < 5; ++lx) {
              const int64_t x = int64_t(4 * bx) - 1 + lx;
              if (x < 0 || x >= d[0]) continue;
              if (cells[(size_t(z) * d[1] + size_t(y)) * d[0] + size_t(x)] == 0) {
                const uint32_t bit = lx + 5 * ly + 25 * lz;
                words[bit >> 5] |= 1u << (bit & 31u);
              }
            }
          }
        }
      }
  });
}

bool cell_visible_reference(const DenseVolume& volume, const ValueMapping& mapping, const std::vector<uint32_t>& prefix,
                            uint32_t x, uint32_t y, uint32_t z) {
  const Dims d = volume.info.dims;
  double lo = volume.raw(x, y, z), hi = lo;
  for (uint32_t k = 0; k < 8; ++k) {
    const double v = volume.raw(std::min(x + (k & 1u), d[0] - 1), std::min(y + ((k >> 1) & 1u), d[1] - 1),
                                std::min(z + (k >> 2), d[2] - 1));
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  return range_occupied(pack_block_range(lo, hi, mapping), prefix);
}

}  // namespace sparsecast
