// The host-built skip maps (core/distance_map.hpp) against their definitions.
#include <gtest/gtest.h>

#include <random>

#include "maps/block_grid.hpp"
#include "maps/distance_map.hpp"
#include "shared_types.h"

namespace sparsecast {
namespace {

std::vector<uint8_t> random_occupancy(const Dims& map, double p, uint32_t seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution occupied(p);
  const size_t n = size_t{map[0]} * map[1] * map[2];
  std::vector<uint8_t> occ(n);
  for (auto& o : occ) o = occupied(rng) ? 0 : 1;
  return occ;
}

TEST(DistanceMap, ChebyshevDistanceMapEqualsBruteForce) {
  struct Case { Dims map; double p; };
  const Case cases[] = {{{37, 29, 23}, 0.002}, {{64, 64, 64}, 0.0002}, {{9, 130, 17}, 0.01},
                        {{50, 40, 70}, 0.001}, {{1, 1, 1}, 1.0},       {{1, 1, 1}, 0.0},
                        {{31, 31, 31}, 0.0},   {{24, 24, 24}, 1.0},     {{3, 2, 1}, 0.5},
                        {{1, 57, 1}, 0.03},    {{61, 1, 1}, 0.05},      {{1, 1, 45}, 0.05},
                        {{20, 20, 20}, 0.3},   {{33, 17, 5}, 0.05}};
  uint32_t seed = 1;
  for (const auto& c : cases) {
    for (int repeat = 0; repeat < 3; ++repeat, ++seed) {
      const auto occ = random_occupancy(c.map, c.p, seed);
      EXPECT_EQ(chebyshev_distance_map(occ, c.map), chebyshev_distance_brute_force(occ, c.map))
          << c.map[0] << "x" << c.map[1] << "x" << c.map[2] << " p " << c.p << " seed " << seed;
    }
  }
}

TEST(DistanceMap, SingleOccupiedBlockAtEveryCornerAndDistancesBeyond255) {
  // One occupied block, in turn at each corner of the grid and in its middle: every diagonal
  // direction of both sweeps is exercised; the long axis has distances up to 299, clamped at 255.
  const Dims map{300, 3, 4};
  for (uint32_t corner = 0; corner < 9; ++corner) {
    std::vector<uint8_t> occ(size_t{map[0]} * map[1] * map[2], 1);
    const uint32_t x = corner == 8 ? 150 : (corner & 1) * (map[0] - 1);
    const uint32_t y = corner == 8 ? 1 : ((corner >> 1) & 1) * (map[1] - 1);
    const uint32_t z = corner == 8 ? 2 : ((corner >> 2) & 1) * (map[2] - 1);
    occ[(size_t(z) * map[1] + y) * map[0] + x] = 0;
    const auto d = chebyshev_distance_map(occ, map);
    EXPECT_EQ(d, chebyshev_distance_brute_force(occ, map)) << corner;
    EXPECT_EQ(*std::max_element(d.begin(), d.end()), corner == 8 ? 150 : 255) << corner;
  }
}

// The octant maps' definition, by brute force: octant o counts occupied blocks q with q_j - b_j
// of sign 0 or o_j (bit j of o set: negative) on every axis.
std::vector<uint8_t> octant_brute_force(const std::vector<uint8_t>& occ, const Dims& map) {
  const int nx = int(map[0]), ny = int(map[1]), nz = int(map[2]);
  std::vector<uint8_t> out(8 * occ.size(), 255);
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        const size_t i = (size_t(z) * ny + y) * nx + x;
        for (int o = 0; o < 8; ++o) {
          int best = 255;
          for (int qz = 0; qz < nz; ++qz)
            for (int qy = 0; qy < ny; ++qy)
              for (int qx = 0; qx < nx; ++qx) {
                if (occ[(size_t(qz) * ny + qy) * nx + qx] != 0) continue;
                const int d[3] = {qx - x, qy - y, qz - z};
                bool inside = true;
                for (int j = 0; j < 3; ++j) inside = inside && (d[j] == 0 || ((o >> j) & 1 ? d[j] < 0 : d[j] > 0));
                if (inside) best = std::min(best, std::max({std::abs(d[0]), std::abs(d[1]), std::abs(d[2])}));
              }
          out[o * occ.size() + i] = uint8_t(best);
        }
      }
  return out;
}

TEST(DistanceMap, OctantMapsEqualBruteForceAndTheirMinimumIsTheChebyshevMap) {
  struct Case { Dims map; double p; };
  const Case cases[] = {{{17, 13, 11}, 0.01}, {{9, 30, 7}, 0.02}, {{1, 1, 1}, 1.0}, {{1, 1, 1}, 0.0},
                        {{12, 12, 12}, 0.0}, {{5, 5, 5}, 1.0}, {{1, 23, 1}, 0.05}, {{20, 1, 3}, 0.05},
                        {{14, 14, 14}, 0.2}};
  uint32_t seed = 100;
  for (const auto& c : cases) {
    for (int repeat = 0; repeat < 2; ++repeat, ++seed) {
      const auto occ = random_occupancy(c.map, c.p, seed);
      std::vector<uint8_t> octants;
      octant_distance_maps(occ, c.map, octants);
      ASSERT_EQ(octants, octant_brute_force(occ, c.map)) << c.map[0] << "x" << c.map[1] << "x" << c.map[2] << " seed " << seed;
      const auto iso = chebyshev_distance_map(occ, c.map);
      for (size_t i = 0; i < iso.size(); ++i) {
        uint8_t least = 255;
        for (int o = 0; o < 8; ++o) least = std::min(least, octants[o * iso.size() + i]);
        ASSERT_EQ(iso[i], least) << i;
      }
    }
  }
}

// Column runs by their definition: walk from each block along the axis in octant o's direction
// while the blocks are empty (occupancy != 0), the block itself included, clamped at 255.
TEST(DistanceMap, ColumnRunsEqualAWalkAlongTheAxis) {
  struct Case { Dims map; double p; };
  const Case cases[] = {{{17, 13, 11}, 0.05}, {{9, 30, 7}, 0.2}, {{1, 1, 1}, 1.0}, {{1, 1, 1}, 0.0},
                        {{300, 2, 1}, 0.0},  {{1, 3, 300}, 0.002}, {{2, 290, 2}, 0.0}, {{14, 14, 14}, 0.5}};
  uint32_t seed = 300;
  for (const auto& c : cases) {
    const auto occ = random_occupancy(c.map, c.p, seed++);
    const int n[3] = {int(c.map[0]), int(c.map[1]), int(c.map[2])};
    std::vector<uint8_t> runs(occ.size(), 77);
    for (int o = 0; o < 8; ++o)
      for (int axis = 0; axis < 3; ++axis) {
        octant_column_runs(occ, c.map, o, axis, runs.data());
        const int s = (o >> axis) & 1 ? -1 : 1;
        for (int z = 0; z < n[2]; ++z)
          for (int y = 0; y < n[1]; ++y)
            for (int x = 0; x < n[0]; ++x) {
              int p[3] = {x, y, z}, run = 0;
              while (p[axis] >= 0 && p[axis] < n[axis] && occ[(size_t(p[2]) * n[1] + p[1]) * n[0] + p[0]] != 0) {
                ++run;
                p[axis] += s;
              }
              const size_t i = (size_t(z) * n[1] + y) * n[0] + x;
              ASSERT_EQ(runs[i], std::min(run, 255)) << c.map[0] << "x" << c.map[1] << "x" << c.map[2] << " octant " << o
                                                     << " axis " << axis << " at " << x << "," << y << "," << z;
            }
      }
  }
}

TEST(DistanceMap, TabledOccupancyMapEqualsRangeOccupiedPerBlock) {
  std::mt19937 rng(5);
  std::vector<uint32_t> ranges(200000);
  for (auto& r : ranges) {
    const uint32_t a = rng() & 0xffffu, b = rng() & 0xffffu;
    r = (rng() % 50 == 0) ? shader::kBlockNotResident : (std::min(a, b) | std::max(a, b) << 16);
  }
  std::vector<float> lut(4 * shader::kLutSize, 0.0f);
  for (unsigned k = 1000; k < 1100; ++k) lut[4 * k + 3] = 0.5f;
  const auto prefix = opacity_prefix(lut);
  std::vector<uint8_t> tabled, defined(ranges.size());
  occupancy_map(ranges, prefix, tabled);
  for (size_t i = 0; i < ranges.size(); ++i) defined[i] = range_occupied(ranges[i], prefix) ? 0 : 1;
  EXPECT_EQ(tabled, defined);
  EXPECT_EQ(occupancy_map(ranges, prefix), defined);
  EXPECT_GT(std::count(tabled.begin(), tabled.end(), 0), 1000);
}

}  // namespace
}  // namespace sparsecast
