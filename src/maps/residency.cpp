#include "maps/residency.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <tuple>

#include <tbb/parallel_for.h>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast {

BrickGrid make_brick_grid(const Dims& dims, const Dims& brick) {
  BrickGrid g;
  g.dims = dims;
  g.brick = brick;
  for (int a = 0; a < 3; ++a) g.count[a] = checked::ceil_div(dims[a], brick[a]);
  return g;
}

namespace {

// Calls f(brick index) for every brick that block (bx, by, bz)'s apron range overlaps.
template <typename F>
void for_bricks_of_block(const BlockGrid& grid, const BrickGrid& bricks, uint32_t bx, uint32_t by, uint32_t bz,
                         F&& f, uint32_t apron = 1) {
  uint32_t lo[3], hi[3];
  const uint32_t b[3] = {bx, by, bz};
  for (int a = 0; a < 3; ++a) {
    grid.apron_range(a, b[a], lo[a], hi[a], apron);
    lo[a] /= bricks.brick[a];
    hi[a] /= bricks.brick[a];
  }
  for (uint32_t z = lo[2]; z <= hi[2]; ++z)
    for (uint32_t y = lo[1]; y <= hi[1]; ++y)
      for (uint32_t x = lo[0]; x <= hi[0]; ++x) f(bricks.index(x, y, z));
}

}  // namespace

std::vector<uint8_t> needed_bricks(const std::vector<uint8_t>& occupancy, const BlockGrid& grid,
                                   const BrickGrid& bricks, uint32_t apron) {
  if (occupancy.size() != grid.block_count() || grid.volume != bricks.dims)
    throw Error("internal error: occupancy map and brick grid do not match");
  std::vector<uint8_t> needed(bricks.brick_count(), 0);
  size_t i = 0;
  for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i)
        if (occupancy[i] == 0) for_bricks_of_block(grid, bricks, bx, by, bz, [&](size_t k) { needed[k] = 1; }, apron);
  return needed;
}

bool box_in_view(const ViewRays& v, const Vec3& lo, const Vec3& hi) {
  // Solve d = a F + b R + c U (Cramer) for each corner d = p - eye: perspective rays are
  // F + x R + y U with |x|, |y| <= 1, so inside means a > 0, |b| <= a, |c| <= a; orthographic
  // rays start at eye + x R + y U, so inside means a >= 0, |b|, |c| <= 1. F, R, U need not be orthogonal
  // (anisotropic spacing), only independent.
  const Vec3 F = v.forward, R = v.right, U = v.up;
  const double det = dot(F, cross(R, U));
  if (!(std::fabs(det) > 1e-300)) return true;  // degenerate view: keep everything
  int outside[5] = {0, 0, 0, 0, 0};  // a < 0, b > a|1, -b > a|1, c > a|1, -c > a|1
  for (int k = 0; k < 8; ++k) {
    const Vec3 p{k & 1 ? hi.x : lo.x, k & 2 ? hi.y : lo.y, k & 4 ? hi.z : lo.z};
    const Vec3 d = p - v.eye;
    const double a = dot(d, cross(R, U)) / det, b = dot(F, cross(d, U)) / det, c = dot(F, cross(R, d)) / det;
    const double limit = v.ortho ? 1.0 : a;
    outside[0] += a < 0;  // behind the eye (orthographic rays also start at the eye's plane)
    outside[1] += b > limit;
    outside[2] += -b > limit;
    outside[3] += c > limit;
    outside[4] += -c > limit;
  }
  for (int plane = 0; plane < 5; ++plane)
    if (outside[plane] == 8) return false;
  return true;
}

ResidencyPlan plan_residency(const std::vector<uint8_t>& needed, const BrickGrid& bricks, uint64_t page_bytes,
                             uint64_t budget_bytes, const Vec3& eye, const std::vector<uint8_t>* page_cost,
                             const ViewRays* view) {
  if (needed.size() != bricks.brick_count()) throw Error("internal error: brick mask has the wrong size");
  ResidencyPlan plan;
  plan.needed = needed;
  plan.resident.assign(needed.size(), 0);
  plan.budget_bytes = budget_bytes;
  std::vector<uint32_t> order;
  for (uint32_t i = 0; i < needed.size(); ++i)
    if (needed[i]) order.push_back(i);
  plan.bricks_needed = order.size();
  if (page_cost && page_cost->size() != needed.size()) throw Error("internal error: page cost has the wrong size");
  auto cost = [&](uint32_t i) -> uint64_t { return page_cost ? (*page_cost)[i] : 1u; };
  uint64_t pages_needed = 0;
  for (uint32_t i : order) pages_needed += cost(i);
  const uint64_t fit = page_bytes ? budget_bytes / page_bytes : 0;  // pages
  uint64_t pages = pages_needed;
  {
    // In view first, then nearest first: the bricks in front of the viewer occlude the rest.
    // Out-of-view bricks sort after every visible one, by distance among themselves. The order
    // is also what progressive streaming follows, so it is computed even when all fit.
    std::vector<double> distance(needed.size(), 0.0);
    std::vector<uint8_t> out_of_view(needed.size(), 0);
    for (uint32_t i : order) {
      const auto [bx, by, bz] = bricks.coords(i);
      const Vec3 lo{double(bx) * bricks.brick[0], double(by) * bricks.brick[1], double(bz) * bricks.brick[2]};
      const Vec3 hi{std::min<double>(lo.x + bricks.brick[0], bricks.dims[0]),
                    std::min<double>(lo.y + bricks.brick[1], bricks.dims[1]),
                    std::min<double>(lo.z + bricks.brick[2], bricks.dims[2])};
      distance[i] = length((lo + hi) * 0.5 - eye);
      out_of_view[i] = view && !box_in_view(*view, lo, hi);
    }
    std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
      return std::tie(out_of_view[a], distance[a]) < std::tie(out_of_view[b], distance[b]);
    });
  }
  if (pages_needed > fit) {
    std::vector<uint32_t> kept;
    pages = 0;
    for (uint32_t i : order)
      if (pages + cost(i) <= fit) kept.push_back(i), pages += cost(i);
    order = std::move(kept);
  }
  for (uint32_t i : order) plan.resident[i] = 1;
  plan.bricks_resident = order.size();
  plan.bricks_missing = plan.bricks_needed - plan.bricks_resident;
  plan.bytes_resident = pages * page_bytes;
  plan.order = std::move(order);
  return plan;
}

std::vector<uint32_t> sparse_block_ranges(const std::vector<uint32_t>& summary_ranges, const BlockGrid& summary_grid,
                                          const BlockGrid& grid, const BrickGrid& bricks,
                                          const std::vector<uint8_t>& resident, uint32_t apron) {
  if (summary_ranges.size() != summary_grid.block_count() || summary_grid.volume != grid.volume ||
      grid.volume != bricks.dims || resident.size() != bricks.brick_count())
    throw Error("internal error: block summaries, block grid and brick grid do not match");
  std::vector<uint32_t> merged = merge_block_ranges(summary_ranges, summary_grid, grid);
  // Layers in parallel: each block is decided alone.
  tbb::parallel_for(uint32_t(0), grid.map[2], [&](uint32_t bz) {
    size_t i = size_t(bz) * grid.map[1] * grid.map[0];
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
        bool all_resident = true;
        for_bricks_of_block(grid, bricks, bx, by, bz, [&](size_t k) { all_resident = all_resident && resident[k]; }, apron);
        if (!all_resident) merged[i] = kBlockNotResident;
      }
  });
  return merged;
}

std::vector<uint32_t> merge_block_ranges(const std::vector<uint32_t>& summary_ranges, const BlockGrid& summary_grid,
                                         const BlockGrid& grid) {
  if (summary_ranges.size() != summary_grid.block_count() || summary_grid.volume != grid.volume)
    throw Error("internal error: block summaries and block grid do not match");
  if (summary_grid.block == grid.block) return summary_ranges;
  // Merge: min of the low halves, max of the high halves. Start from the neutral (65535, 0).
  std::vector<uint32_t> merged(grid.block_count(), kBlockNotResident);
  size_t i = 0;
  for (uint32_t sz = 0; sz < summary_grid.map[2]; ++sz)
    for (uint32_t sy = 0; sy < summary_grid.map[1]; ++sy)
      for (uint32_t sx = 0; sx < summary_grid.map[0]; ++sx, ++i) {
        const uint32_t s[3] = {sx, sy, sz};
        uint32_t b[3];
        // The renderer block holding this summary block's first voxel (the last block also
        // holds the remainder, as in BlockGrid).
        for (int a = 0; a < 3; ++a) b[a] = std::min(s[a] * summary_grid.block / grid.block, grid.map[a] - 1);
        uint32_t& m = merged[(size_t(b[2]) * grid.map[1] + b[1]) * grid.map[0] + b[0]];
        const uint32_t r = summary_ranges[i];
        m = std::min(m & 0xffffu, r & 0xffffu) | (std::max(m >> 16, r >> 16) << 16);
      }
  return merged;
}

VolumeSplit plan_split(const BrickGrid& bricks, uint64_t page_bytes, uint64_t max_image_bytes, uint32_t max_dimension,
                       uint32_t max_images) {
  VolumeSplit split;
  const Dims& d = bricks.dims;
  const uint64_t layer_bytes = uint64_t(bricks.count[0]) * bricks.count[1] * page_bytes;
  if (d[0] > max_dimension || d[1] > max_dimension) {
    split.why_not = "its width or height exceeds maxImageDimension3D " + std::to_string(max_dimension);
    return split;
  }
  if (layer_bytes * bricks.count[2] <= max_image_bytes && d[2] <= max_dimension) {
    split.possible = true;  // one image
    return split;
  }
  // Layers per image: S / depth own layers plus one for the overlap slice.
  const uint64_t layers = max_image_bytes / layer_bytes;
  const uint32_t brick_depth = bricks.brick[2];
  uint64_t own = layers >= 2 ? layers - 1 : 0;
  own = std::min<uint64_t>(own, (max_dimension - 1) / brick_depth);  // S + 1 <= max dimension
  if (own == 0) {
    split.why_not = "one layer of bricks (" + std::to_string(layer_bytes >> 20) + " MiB) plus its overlap exceeds the per-image limit of " +
                    std::to_string(max_image_bytes >> 20) + " MiB";
    return split;
  }
  split.slab_depth = uint32_t(own * brick_depth);
  split.images = (d[2] + split.slab_depth - 1) / split.slab_depth;
  if (split.images > max_images) {
    split.why_not = "it needs " + std::to_string(split.images) + " images of " + std::to_string(split.slab_depth) +
                    " slices, more than the " + std::to_string(max_images) + " the shader binds";
    return split;
  }
  if (split.images == 1) split.slab_depth = 0;
  split.possible = true;
  return split;
}

std::vector<uint8_t> split_page_cost(const BrickGrid& bricks, const VolumeSplit& split) {
  std::vector<uint8_t> cost(bricks.brick_count(), 1);
  if (!split.slab_depth) return cost;
  const uint32_t per_image = split.slab_depth / bricks.brick[2];
  for (uint32_t bz = per_image; bz < bricks.count[2]; bz += per_image)
    for (uint32_t by = 0; by < bricks.count[1]; ++by)
      for (uint32_t bx = 0; bx < bricks.count[0]; ++bx) cost[bricks.index(bx, by, bz)] = 2;
  return cost;
}

ResidencyChange residency_change(const std::vector<uint8_t>& before, const std::vector<uint8_t>& after) {
  if (before.size() != after.size()) throw Error("internal error: residency masks differ in size");
  ResidencyChange change;
  for (uint32_t i = 0; i < after.size(); ++i) {
    if (after[i] && !before[i]) change.bind.push_back(i);
    if (before[i] && !after[i]) change.unbind.push_back(i);
  }
  return change;
}

}  // namespace sparsecast

namespace sparsecast {

CoarseFootprint coarse_footprint(const BlockGrid& grid, uint32_t bx, uint32_t by, uint32_t bz, const Dims& coarse_dims,
                                 double scale, uint32_t apron) {
  CoarseFootprint f;
  const uint32_t b[3] = {bx, by, bz};
  for (int a = 0; a < 3; ++a) {
    const double u0 = double(b[a]) * grid.block;
    const double u1 = b[a] + 1 == grid.map[a] ? double(grid.volume[a]) : double(b[a] + 1) * grid.block;
    const double top = double(coarse_dims[a]) - 1.0;
    // The shader clamps x = u * scale - 1/2 to [0, d_c - 1] and reads floor(x) and floor(x) + 1.
    const double x0 = std::clamp(u0 * scale - 0.5, 0.0, top), x1 = std::clamp(u1 * scale - 0.5, 0.0, top);
    const uint32_t lo = uint32_t(std::floor(x0));
    f.lo[a] = lo > apron ? lo - apron : 0;
    f.hi[a] = std::min(uint32_t(std::floor(x1)) + 1 + apron, coarse_dims[a] - 1);
  }
  return f;
}

namespace {

// Merged packed range of the coarse summary blocks whose core holds any voxel of the footprint
// (their aprons cover it), and whether all coarse bricks of the footprint are resident.
uint32_t footprint_range(const CoarseFootprint& f, const std::vector<uint32_t>& coarse_ranges, const BlockGrid& cg) {
  uint32_t lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::min(f.lo[a] / cg.block, cg.map[a] - 1);
    hi[a] = std::min(f.hi[a] / cg.block, cg.map[a] - 1);
  }
  uint32_t m = kBlockNotResident;
  for (uint32_t z = lo[2]; z <= hi[2]; ++z)
    for (uint32_t y = lo[1]; y <= hi[1]; ++y)
      for (uint32_t x = lo[0]; x <= hi[0]; ++x) {
        const uint32_t r = coarse_ranges[(size_t(z) * cg.map[1] + y) * cg.map[0] + x];
        m = std::min(m & 0xffffu, r & 0xffffu) | (std::max(m >> 16, r >> 16) << 16);
      }
  return m;
}

template <typename F>
void for_coarse_bricks(const CoarseFootprint& f, const BrickGrid& bricks, F&& fn) {
  for (uint32_t z = f.lo[2] / bricks.brick[2]; z <= f.hi[2] / bricks.brick[2]; ++z)
    for (uint32_t y = f.lo[1] / bricks.brick[1]; y <= f.hi[1] / bricks.brick[1]; ++y)
      for (uint32_t x = f.lo[0] / bricks.brick[0]; x <= f.hi[0] / bricks.brick[0]; ++x) fn(bricks.index(x, y, z));
}

bool fine_resident_block(const BlockGrid& grid, const BrickGrid& bricks, const std::vector<uint8_t>& resident,
                         uint32_t bx, uint32_t by, uint32_t bz, uint32_t apron) {
  bool all = true;
  for_bricks_of_block(grid, bricks, bx, by, bz, [&](size_t k) { all = all && resident[k]; }, apron);
  return all;
}

}  // namespace

namespace {
// Sets a mask byte that tasks of one parallel pass may set at once (all store the same value, so
// relaxed order is enough; every access goes through atomic_ref).
void mark_shared(uint8_t& byte) {
  std::atomic_ref<uint8_t> mark(byte);
  if (!mark.load(std::memory_order_relaxed)) mark.store(1, std::memory_order_relaxed);
}
}  // namespace

std::vector<uint8_t> coarse_reserve(const std::vector<uint32_t>& fine_ranges, const std::vector<uint32_t>& prefix,
                                    const BlockGrid& grid, const BrickGrid& coarse_bricks, double scale,
                                    SampleApron apron) {
  if (fine_ranges.size() != grid.block_count()) throw Error("internal error: fine ranges size");
  std::vector<uint8_t> reserve(coarse_bricks.brick_count(), 0);
  // One task per layer of blocks; layers share coarse bricks at their edges, so the marks are
  // relaxed atomic stores of the same value (the order does not matter).
  tbb::parallel_for(0u, grid.map[2], [&](uint32_t bz) {
    size_t i = size_t(bz) * grid.map[1] * grid.map[0];
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
        if (!range_occupied(fine_ranges[i], prefix)) continue;
        const CoarseFootprint f = coarse_footprint(grid, bx, by, bz, coarse_bricks.dims, scale, apron.coarse());
        for_coarse_bricks(f, coarse_bricks, [&](size_t k) { mark_shared(reserve[k]); });
      }
  });
  return reserve;
}

MultiResolution plan_multires(const std::vector<uint8_t>& fine_needed, const BrickGrid& fine_bricks,
                              const std::vector<uint8_t>& fine_page_cost, const BlockGrid& grid,
                              const std::vector<uint32_t>& coarse_ranges, const BlockGrid& coarse_grid,
                              const BrickGrid& coarse_bricks, double scale, const std::vector<uint32_t>& prefix,
                              uint64_t page_bytes, uint64_t budget_bytes, const Vec3& eye, const ViewRays* view,
                              SampleApron apron, const std::vector<uint32_t>* fine_ranges,
                              const std::vector<uint8_t>* reserve_given) {
  if (fine_ranges && fine_ranges->size() != grid.block_count()) throw Error("internal error: fine ranges size");
  // A block that is empty at the fine level draws nothing in the dense image: never substituted.
  auto fine_empty = [&](size_t i) { return fine_ranges && !range_occupied((*fine_ranges)[i], prefix); };
  // Reserve: coarse bricks of every block that is occupied under its coarse range, or with fine
  // ranges of every block occupied at the fine level (coarse_reserve).
  std::vector<uint8_t> reserve;
  std::vector<uint8_t> coarse_occupied;  // without fine ranges only
  if (reserve_given) {
    if (!fine_ranges) throw Error("internal error: a given reserve needs the fine ranges");
    reserve = *reserve_given;
  } else if (fine_ranges) {
    reserve = coarse_reserve(*fine_ranges, prefix, grid, coarse_bricks, scale, apron);
  } else {
    reserve.assign(coarse_bricks.brick_count(), 0);
    // Footprints are recomputed rather than stored: a 2048 x 2048 x 2612 level has 171 M blocks.
    coarse_occupied.assign(grid.block_count(), 0);
    size_t i = 0;
    for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
      for (uint32_t by = 0; by < grid.map[1]; ++by)
        for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
          const CoarseFootprint f = coarse_footprint(grid, bx, by, bz, coarse_bricks.dims, scale, apron.coarse());
          if (range_occupied(footprint_range(f, coarse_ranges, coarse_grid), prefix)) {
            coarse_occupied[i] = 1;
            for_coarse_bricks(f, coarse_bricks, [&](size_t k) { reserve[k] = 1; });
          }
        }
  }
  uint64_t reserve_pages = 0;
  for (uint8_t r : reserve) reserve_pages += r;
  MultiResolution m;
  m.coarse_reserve = reserve;
  const uint64_t reserve_bytes = reserve_pages * page_bytes;
  const uint64_t fine_budget = budget_bytes > reserve_bytes ? budget_bytes - reserve_bytes : 0;
  m.fine = plan_residency(fine_needed, fine_bricks, page_bytes, fine_budget, eye, &fine_page_cost, view);
  // Keep the coarse bricks of the blocks that are substituted and occupied (one task per layer,
  // marks as in coarse_reserve).
  m.coarse_resident.assign(coarse_bricks.brick_count(), 0);
  std::atomic<uint64_t> substituted{0};
  tbb::parallel_for(0u, grid.map[2], [&](uint32_t bz) {
    uint64_t count = 0;
    size_t i = size_t(bz) * grid.map[1] * grid.map[0];
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
        if (fine_empty(i) || fine_resident_block(grid, fine_bricks, m.fine.resident, bx, by, bz, apron.fine)) continue;
        ++count;
        if (coarse_occupied.empty() || coarse_occupied[i])
          for_coarse_bricks(coarse_footprint(grid, bx, by, bz, coarse_bricks.dims, scale, apron.coarse()), coarse_bricks,
                            [&](size_t k) { mark_shared(m.coarse_resident[k]); });
      }
    substituted += count;
  });
  m.blocks_substituted = substituted;
  for (uint8_t r : m.coarse_resident) m.coarse_bricks += r;
  m.coarse_bytes = m.coarse_bricks * page_bytes;
  m.fine.budget_bytes = budget_bytes;
  return m;
}

void multires_block_ranges(const std::vector<uint32_t>& fine_ranges, const BlockGrid& fine_summary_grid,
                           const BlockGrid& grid, const BrickGrid& fine_bricks, const std::vector<uint8_t>& fine_resident,
                           const std::vector<uint32_t>& coarse_ranges, const BlockGrid& coarse_grid,
                           const BrickGrid& coarse_bricks, const std::vector<uint8_t>& coarse_resident, double scale,
                           std::vector<uint32_t>& ranges, std::vector<uint8_t>& lod, SampleApron apron,
                           const std::vector<uint32_t>* prefix) {
  // Summaries already at the renderer's block size are read in place (no 4 B-per-block copy).
  std::vector<uint32_t> merged;
  if (prefix && fine_summary_grid.block != grid.block) merged = merge_block_ranges(fine_ranges, fine_summary_grid, grid);
  const std::vector<uint32_t>& fine_merged = fine_summary_grid.block == grid.block ? fine_ranges : merged;
  ranges = sparse_block_ranges(fine_ranges, fine_summary_grid, grid, fine_bricks, fine_resident, apron.fine);
  lod.assign(grid.block_count(), 0);
  tbb::parallel_for(uint32_t(0), grid.map[2], [&](uint32_t bz) {
    size_t i = size_t(bz) * grid.map[1] * grid.map[0];
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
        if (fine_resident_block(grid, fine_bricks, fine_resident, bx, by, bz, apron.fine)) continue;
        // Empty at the fine level under the table the plan was made for: the dense image draws
        // nothing here, so neither does the stand-in (kBlockNotResident: skipped under any table).
        if (prefix && !range_occupied(fine_merged[i], *prefix)) continue;
        lod[i] = 1;
        const CoarseFootprint f = coarse_footprint(grid, bx, by, bz, coarse_bricks.dims, scale, apron.coarse());
        bool all = true;
        for_coarse_bricks(f, coarse_bricks, [&](size_t k) { all = all && coarse_resident[k]; });
        ranges[i] = all ? footprint_range(f, coarse_ranges, coarse_grid) : kBlockNotResident;
      }
  });
}

std::vector<uint32_t> channel_block_ranges(const LevelResidency& level, const BlockGrid& grid, uint32_t apron) {
  const size_t n = level.bricks.brick_count(), m = level.summary_grid.block_count();
  if (level.resident.size() != level.slots() || level.summary_ranges.size() != m * level.channels)
    throw Error("internal error: channel residency of the wrong size");
  std::vector<uint32_t> out;
  out.reserve(grid.block_count() * level.channels);
  for (uint32_t c = 0; c < level.channels; ++c) {
    const std::vector<uint32_t> summary(level.summary_ranges.begin() + c * m, level.summary_ranges.begin() + (c + 1) * m);
    const std::vector<uint8_t> resident(level.resident.begin() + c * n, level.resident.begin() + (c + 1) * n);
    std::vector<uint32_t> r = sparse_block_ranges(summary, level.summary_grid, grid, level.bricks, resident, apron);
    for (uint32_t& x : r)
      if (x == kBlockNotResident) x = shader::kChannelAbsent;
    out.insert(out.end(), r.begin(), r.end());
  }
  return out;
}

}  // namespace sparsecast
