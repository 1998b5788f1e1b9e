// The cell map (core/cell_map.hpp) against its definition.
#include <gtest/gtest.h>

#include <random>

#include "maps/block_grid.hpp"
#include "maps/cell_map.hpp"
#include "core/volume.hpp"
#include "shared_types.h"

namespace sparsecast {
namespace {

DenseVolume random_volume(const Dims& d, VoxelType type, uint32_t seed) {
  DenseVolume v;
  v.info.dims = d;
  v.info.type = type;
  v.data.resize(v.info.byte_size());
  std::mt19937 rng(seed);
  // Smooth-ish values: a few levels with noise, so that cells of both kinds occur.
  for (size_t i = 0; i < v.info.voxel_count(); ++i) {
    const uint32_t r = rng();
    const double value = (r % 7 == 0) ? double(r % 200) : double((r >> 8) % 40);
    store_voxel(v, i, type == VoxelType::Int16 ? value - 100.0 : value);
  }
  return v;
}

// A table with opacity only in [lo, hi] of the mapping's range (fractions).
std::vector<uint32_t> window_prefix(double lo, double hi) {
  std::vector<float> lut(4 * shader::kLutSize, 0.0f);
  for (unsigned k = 0; k < shader::kLutSize; ++k) {
    const double t = double(k) / (shader::kLutSize - 1);
    if (t >= lo && t <= hi) lut[4 * k + 3] = 0.5f;
  }
  return opacity_prefix(lut);
}

TEST(CellMap, CellOccupancyEqualsTheDefinition) {
  const VoxelType types[] = {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16};
  const Dims dims[] = {{13, 9, 7}, {1, 1, 1}, {1, 17, 3}, {8, 1, 5}, {20, 20, 2}};
  uint32_t seed = 3;
  for (const VoxelType type : types)
    for (const Dims& d : dims) {
      const DenseVolume v = random_volume(d, type, seed++);
      const auto [lo, hi] = value_range(v);
      const ValueMapping m = make_value_mapping(type, lo, hi + 1, shader::kLutSize);
      for (const auto& [a, b] : {std::pair{0.5, 0.9}, std::pair{0.0, 0.05}, std::pair{0.99, 1.0}, std::pair{2.0, 3.0}}) {
        const auto prefix = window_prefix(a, b);
        std::vector<uint8_t> cells;
        cell_occupancy(v, m, prefix, cells);
        ASSERT_EQ(cells.size(), v.info.voxel_count());
        size_t visible = 0;
        for (uint32_t z = 0; z < d[2]; ++z)
          for (uint32_t y = 0; y < d[1]; ++y)
            for (uint32_t x = 0; x < d[0]; ++x) {
              const bool want = cell_visible_reference(v, m, prefix, x, y, z);
              const uint8_t got = cells[(size_t(z) * d[1] + y) * d[0] + x];
              ASSERT_EQ(got, want ? 0 : 1) << "cell " << x << "," << y << "," << z << " of " << d[0] << "x" << d[1]
                                           << "x" << d[2];
              visible += want;
            }
        if (a > 1.0) EXPECT_EQ(visible, 0u);  // a table with no opacity in the data's range
      }
    }
}

TEST(CellMap, BlockMasksHoldTheFiveCubedCellsOfEachBlock) {
  const Dims d{23, 18, 9};
  std::mt19937 rng(11);
  std::vector<uint8_t> cells(size_t(d[0]) * d[1] * d[2]);
  for (auto& c : cells) c = rng() % 3 == 0 ? 0 : 1;
  const BlockGrid grid = make_block_grid(d, 4);
  std::vector<uint32_t> masks;
  block_cell_masks(cells, d, grid.map, masks);
  ASSERT_EQ(masks.size(), grid.block_count() * 4);
  for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx) {
        const uint32_t* w = &masks[((size_t(bz) * grid.map[1] + by) * grid.map[0] + bx) * 4];
        EXPECT_EQ(w[3] >> (125 - 96), 0u) << "bits past 125 are clear";
        for (uint32_t l = 0; l < 125; ++l) {
          const int x = int(4 * bx) - 1 + int(l % 5), y = int(4 * by) - 1 + int(l / 5 % 5), z = int(4 * bz) - 1 + int(l / 25);
          const bool inside = x >= 0 && y >= 0 && z >= 0 && x < int(d[0]) && y < int(d[1]) && z < int(d[2]);
          const bool visible = inside && cells[(size_t(z) * d[1] + y) * d[0] + x] == 0;
          ASSERT_EQ((w[l >> 5] >> (l & 31)) & 1u, visible ? 1u : 0u) << "block " << bx << "," << by << "," << bz << " bit " << l;
        }
      }
}

}  // namespace
}  // namespace sparsecast
