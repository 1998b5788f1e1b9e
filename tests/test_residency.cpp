// The residency planner (CPU): needed bricks follow the apron rule, the budget is never exceeded
// and nearest bricks win, and renderer blocks touching a missing brick are marked not resident.
#include <gtest/gtest.h>

#include <algorithm>

#include "maps/residency.hpp"

using namespace sparsecast;

namespace {
size_t count(const std::vector<uint8_t>& m) { return size_t(std::count(m.begin(), m.end(), uint8_t(1))); }
}  // namespace

TEST(Residency, NeededBricksIncludeEveryBrickAnOccupiedApronTouches) {
  // 128 x 64 x 64 voxels, bricks 64 x 32 x 32 (2 x 2 x 2), blocks 4^3 (32 x 16 x 16).
  const Dims dims{128, 64, 64};
  const BlockGrid grid = make_block_grid(dims, 4);
  const BrickGrid bricks = make_brick_grid(dims, {64, 32, 32});
  std::vector<uint8_t> occupancy(grid.block_count(), 1);
  auto block = [&](uint32_t x, uint32_t y, uint32_t z) -> uint8_t& {
    return occupancy[(size_t(z) * grid.map[1] + y) * grid.map[0] + x];
  };
  block(5, 3, 3) = 0;  // voxels 20..23 x 12..15 x 12..15, apron 19..24: inside brick (0, 0, 0)
  auto needed = needed_bricks(occupancy, grid, bricks);
  EXPECT_EQ(count(needed), 1u);
  EXPECT_EQ(needed[bricks.index(0, 0, 0)], 1);
  block(5, 3, 3) = 1;
  block(15, 7, 7) = 0;  // voxels 60..63 x 28..31 x 28..31: the apron reaches 64 / 32 / 32
  needed = needed_bricks(occupancy, grid, bricks);
  EXPECT_EQ(count(needed), 8u);  // all eight bricks around the corner
  block(15, 7, 7) = 1;
  block(16, 0, 0) = 0;  // voxels 64..67: the apron reaches back to 63 in brick x = 0
  needed = needed_bricks(occupancy, grid, bricks);
  EXPECT_EQ(needed[bricks.index(0, 0, 0)], 1);
  EXPECT_EQ(needed[bricks.index(1, 0, 0)], 1);
  EXPECT_EQ(count(needed), 2u);
}

TEST(Residency, BudgetKeepsTheNearestNeededBricksAndNeverMore) {
  const BrickGrid bricks = make_brick_grid({640, 32, 32}, {64, 32, 32});  // 10 bricks along x
  std::vector<uint8_t> needed(10, 1);
  needed[3] = 0;
  const uint64_t page = 65536;
  const ResidencyPlan all = plan_residency(needed, bricks, page, 100 * page, {0, 0, 0});
  EXPECT_EQ(all.resident, needed);
  EXPECT_EQ(all.bricks_missing, 0u);
  const ResidencyPlan some = plan_residency(needed, bricks, page, 4 * page + page - 1, {640, 16, 16});
  EXPECT_EQ(some.bricks_resident, 4u);
  EXPECT_LE(some.bytes_resident, some.budget_bytes);
  EXPECT_EQ(some.bricks_missing, 5u);
  for (uint32_t i : {6u, 7u, 8u, 9u}) EXPECT_EQ(some.resident[i], 1) << i;  // nearest to x = 640
  const ResidencyPlan none = plan_residency(needed, bricks, page, page - 1, {0, 0, 0});
  EXPECT_EQ(none.bricks_resident, 0u);
}

TEST(Residency, BlocksTouchingAMissingBrickAreMarkedNotResident) {
  const Dims dims{128, 32, 32};
  const BlockGrid summary = make_block_grid(dims, 4), grid8 = make_block_grid(dims, 8);
  const BrickGrid bricks = make_brick_grid(dims, {64, 32, 32});
  std::vector<uint32_t> ranges(summary.block_count());
  for (size_t i = 0; i < ranges.size(); ++i) ranges[i] = uint32_t(i % 100) | (uint32_t(200 + i % 50) << 16);
  const std::vector<uint8_t> resident = {1, 0};  // brick x = 1 missing
  const auto merged = sparse_block_ranges(ranges, summary, grid8, bricks, resident);
  ASSERT_EQ(merged.size(), grid8.block_count());
  for (uint32_t bz = 0; bz < grid8.map[2]; ++bz)
    for (uint32_t by = 0; by < grid8.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid8.map[0]; ++bx) {
        const uint32_t m = merged[(size_t(bz) * grid8.map[1] + by) * grid8.map[0] + bx];
        // Block 7 covers 56..63 with apron 55..64: it touches brick 1.
        if (bx >= 7) {
          EXPECT_EQ(m, kBlockNotResident) << bx;
        } else {  // the merge of its two summary blocks per axis
          uint32_t lo = 0xffff, hi = 0;
          for (uint32_t z = 2 * bz; z < 2 * bz + 2; ++z)
            for (uint32_t y = 2 * by; y < 2 * by + 2; ++y)
              for (uint32_t x = 2 * bx; x < 2 * bx + 2; ++x) {
                const uint32_t r = ranges[(size_t(z) * summary.map[1] + y) * summary.map[0] + x];
                lo = std::min(lo, r & 0xffff), hi = std::max(hi, r >> 16);
              }
          EXPECT_EQ(m, lo | hi << 16) << bx;
        }
      }
  // The occupancy twin reads kBlockNotResident as empty, whatever the table.
  std::vector<uint32_t> prefix(shader::kLutSize + 1);
  for (size_t k = 0; k < prefix.size(); ++k) prefix[k] = uint32_t(k);  // every entry opaque
  EXPECT_EQ(occupancy_map({kBlockNotResident}, prefix)[0], 1);
  EXPECT_EQ(residency_change({1, 0, 1, 0}, {1, 1, 0, 0}).bind, std::vector<uint32_t>{1});
  EXPECT_EQ(residency_change({1, 0, 1, 0}, {1, 1, 0, 0}).unbind, std::vector<uint32_t>{2});
}

TEST(Residency, BricksInTheViewFrustumComeFirst) {
  // 10 bricks along x; the eye at x = 320 looks along +x: bricks 5..9 are in view, 0..4 behind.
  const BrickGrid bricks = make_brick_grid({640, 32, 32}, {64, 32, 32});
  const std::vector<uint8_t> needed(10, 1);
  ViewRays view;
  view.eye = {330, 16, 16};
  view.forward = {1, 0, 0};
  view.right = {0, 0.5, 0};
  view.up = {0, 0, 0.5};
  const uint64_t page = 65536;
  const ResidencyPlan plan = plan_residency(needed, bricks, page, 4 * page, view.eye, nullptr, &view);
  // Brick 4 (256..320) is nearest but behind the eye; the four nearest in view are 5..8.
  for (uint32_t i : {5u, 6u, 7u, 8u}) EXPECT_EQ(plan.resident[i], 1) << i;
  EXPECT_EQ(plan.resident[4], 0);
  EXPECT_EQ(plan.order, (std::vector<uint32_t>{5, 6, 7, 8}));  // the order progressive streaming follows
  const ResidencyPlan all = plan_residency(needed, bricks, page, 100 * page, view.eye, nullptr, &view);
  EXPECT_EQ(all.order, (std::vector<uint32_t>{5, 6, 7, 8, 9, 4, 3, 2, 1, 0}));  // all fit: still by priority
  EXPECT_FALSE(box_in_view(view, {0, 0, 0}, {64, 32, 32}));
  EXPECT_TRUE(box_in_view(view, {320, 0, 0}, {384, 32, 32}));  // holds the eye
  view.ortho = true;
  view.right = {0, 8, 0};
  view.up = {0, 0, 8};
  EXPECT_FALSE(box_in_view(view, {0, 0, 0}, {64, 32, 32}));     // orthographic rays start at the eye
  EXPECT_TRUE(box_in_view(view, {400, 0, 0}, {464, 32, 32}));
  EXPECT_FALSE(box_in_view(view, {400, 40, 0}, {464, 60, 32}));  // beyond y = 16 + 8
}

// The effect apron (2 voxels with gradients): the range grows by the apron on both sides, and
// because blocks tile bricks (brick edges are multiples of B), a block reaches a neighbouring
// brick with 2 voxels exactly when it does with 1: shading costs no extra residency.
TEST(Residency, EffectApronGrowsTheRangeButNotTheBricks) {
  const BlockGrid grid = make_block_grid({100, 64, 40}, 4);
  uint32_t lo, hi;
  grid.apron_range(0, 3, lo, hi, 2);
  EXPECT_EQ(lo, 10u);
  EXPECT_EQ(hi, 17u);
  grid.apron_range(0, 0, lo, hi, 2);
  EXPECT_EQ(lo, 0u);
  grid.apron_range(0, grid.map[0] - 1, lo, hi, 2);
  EXPECT_EQ(hi, 99u);
  grid.apron_range(1, 3, lo, hi, 1);
  EXPECT_EQ(lo, 11u);
  EXPECT_EQ(hi, 16u);
  const BrickGrid bricks = make_brick_grid(grid.volume, {32, 32, 16});
  std::vector<uint8_t> occupancy(grid.block_count(), 1);
  for (size_t i = 0; i < occupancy.size(); i += 37) occupancy[i] = 0;
  EXPECT_EQ(needed_bricks(occupancy, grid, bricks, 2), needed_bricks(occupancy, grid, bricks, 1));
}

// With gradients a coarse sample reads +-1 coarse voxel more: the footprint grows by one coarse
// voxel on each side (clamped to the level). Because blocks and bricks are aligned (block edges
// at multiples of 4 fine voxels, so the footprint ends on an even coarse voxel and grows to an
// odd one, while coarse brick edges are even), the wider footprint never reaches another coarse
// brick: the shaded stand-in costs no extra residency either.
TEST(Residency, CoarseFootprintGrowsByTheGradientApron) {
  const BlockGrid grid = make_block_grid({192, 96, 96}, 4);
  const Dims coarse{96, 48, 48};
  const CoarseFootprint plain = coarse_footprint(grid, 10, 0, 23, coarse, 0.5);
  const CoarseFootprint wide = coarse_footprint(grid, 10, 0, 23, coarse, 0.5, 1);
  EXPECT_EQ(plain.lo[0], 19u);  // u in [40, 44]: x = u / 2 - 1/2 in [19.5, 21.5]
  EXPECT_EQ(plain.hi[0], 22u);
  EXPECT_EQ(wide.lo[0], 18u);
  EXPECT_EQ(wide.hi[0], 23u);
  EXPECT_EQ(wide.lo[1], 0u);   // clamped at the faces
  EXPECT_EQ(wide.hi[2], 47u);
  const Dims brick{64, 32, 32};
  for (uint32_t b = 0; b < grid.map[0]; ++b) {
    const CoarseFootprint p = coarse_footprint(grid, b, 0, 0, coarse, 0.5), w = coarse_footprint(grid, b, 0, 0, coarse, 0.5, 1);
    EXPECT_EQ(p.lo[0] / brick[0], w.lo[0] / brick[0]) << b;
    EXPECT_EQ(p.hi[0] / brick[0], w.hi[0] / brick[0]) << b;
  }
}
