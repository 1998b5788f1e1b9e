#pragma once
// Which bricks of a brick file must be resident for a transfer function, and which can be under
// a memory budget (issue 5). CPU only: the GPU layer binds what the plan says, and the renderer's
// block ranges mark every block that could touch a non-resident brick as empty, so that the
// shader never samples an unbound page.
#include <algorithm>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "maps/block_grid.hpp"
#include "core/camera.hpp"
#include "core/vec.hpp"
#include "core/volume.hpp"
#include "shared_types.h"

namespace sparsecast {

// Blocks touching a non-resident brick get shader::kBlockNotResident (shared_types.h): the
// occupancy pass reads min > max as empty.
using shader::kBlockNotResident;

// The bricks of one level: brick b covers [b * brick, min((b + 1) * brick, dims)) per axis.
struct BrickGrid {
  Dims dims{}, brick{}, count{};
  size_t brick_count() const { return size_t(count[0]) * count[1] * count[2]; }
  size_t index(uint32_t bx, uint32_t by, uint32_t bz) const { return (size_t(bz) * count[1] + by) * count[0] + bx; }
  // The inverse of index(): brick coordinates of brick i.
  std::array<uint32_t, 3> coords(size_t i) const {
    return {uint32_t(i % count[0]), uint32_t(i / count[0] % count[1]), uint32_t(i / (size_t(count[0]) * count[1]))};
  }
};
BrickGrid make_brick_grid(const Dims& dims, const Dims& brick);

// needed[i] = 1 for every brick that the apron range of an occupied block (occupancy 0) overlaps:
// every texel that a sample with non-zero opacity can read lies in a needed brick. `apron`:
// voxels read beyond the block (Effects::apron_voxels: 1, or 2 with gradients).
std::vector<uint8_t> needed_bricks(const std::vector<uint8_t>& occupancy, const BlockGrid& grid,
                                   const BrickGrid& bricks, uint32_t apron = 1);

struct ResidencyPlan {
  std::vector<uint8_t> needed, resident;  // per brick
  std::vector<uint32_t> order;            // the resident bricks, highest priority first
  uint64_t bricks_needed = 0, bricks_resident = 0, bricks_missing = 0;  // missing: needed, not resident
  uint64_t bytes_resident = 0, budget_bytes = 0;
};

// Needed bricks by priority (in the view frustum first, then nearest to `eye`: texel coordinates,
// brick centres; ties by brick index), kept while they fit into budget_bytes (page_bytes each):
// every needed brick when all fit. Resident bytes never exceed the budget.
// page_cost (optional, per brick): pages a brick occupies (2 where a split volume keeps a copy of
// its first slice in the image below; see VolumeSplit). view (optional, texel space of this
// level): bricks inside the view frustum come first, nearest first, then the others.
ResidencyPlan plan_residency(const std::vector<uint8_t>& needed, const BrickGrid& bricks, uint64_t page_bytes,
                             uint64_t budget_bytes, const Vec3& eye, const std::vector<uint8_t>* page_cost = nullptr,
                             const ViewRays* view = nullptr);

// Whether the box [lo, hi] may intersect the view frustum of `view` (texel space): false only
// when all eight corners lie outside one of its planes (conservative).
bool box_in_view(const ViewRays& view, const Vec3& lo, const Vec3& hi);

// How a level is split along z into sparse images when one image would exceed a device limit:
// image k holds slices [k S, min((k + 1) S + 1, d)), S a multiple of the brick depth (one slice of
// overlap: a trilinear footprint never spans two images; see shaders/shared_types.h).
struct VolumeSplit {
  bool possible = false;
  uint32_t slab_depth = 0;  // S; 0 when one image holds the level
  uint32_t images = 1;
  std::string why_not;      // when !possible
  // Image k's first slice and depth.
  uint32_t z0(uint32_t k) const { return k * slab_depth; }
  uint32_t depth(uint32_t k, uint32_t d) const {
    return slab_depth ? std::min(slab_depth + 1, d - k * slab_depth) : d;
  }
};
VolumeSplit plan_split(const BrickGrid& bricks, uint64_t page_bytes, uint64_t max_image_bytes, uint32_t max_dimension,
                       uint32_t max_images);
// Pages per brick under a split: 2 for the first brick layer of every image but the first.
std::vector<uint8_t> split_page_cost(const BrickGrid& bricks, const VolumeSplit& split);

// Block ranges for the renderer's blocks (grid, B = 4, 8 or 16) from the file's 4^3 summaries
// (summary_ranges over summary_grid, packed with pack_block_range): a renderer block's range is
// the merge of the summary blocks that start in it (their aprons cover its apron), and
// kBlockNotResident where its apron (`apron` voxels, as for needed_bricks) touches a brick that is
// not resident.
std::vector<uint32_t> sparse_block_ranges(const std::vector<uint32_t>& summary_ranges, const BlockGrid& summary_grid,
                                          const BlockGrid& grid, const BrickGrid& bricks,
                                          const std::vector<uint8_t>& resident, uint32_t apron = 1);

// Packed block ranges (pack_block_range) of one level over a block grid: the file's 4^3
// summaries, or those merged into larger blocks (ScvReader::read_block_ranges(level, mapping, B)),
// which keeps the host's copy at the renderer's resolution instead of the file's.
struct LevelSummaries {
  BlockGrid grid{};
  std::vector<uint32_t> ranges;
};

// The renderer's block ranges (grid) merged from summaries over a finer grid of the same volume:
// a block's range is the merge of the summary blocks that start in it (their aprons cover its
// apron).
std::vector<uint32_t> merge_block_ranges(const std::vector<uint32_t>& summary_ranges, const BlockGrid& summary_grid,
                                         const BlockGrid& grid);

// One pyramid level as residency sees it, the same type for every level (the level drawn and any
// coarser stand-in): its bricks, its block summaries (packed ranges over summary_grid: the file's
// 4^3 blocks or merged ones, see LevelSummaries) and which bricks are resident.
// Several channels streamed (issue 28): `channels` drawn channels share the brick grid; brick
// slot c N + b (N = bricks.brick_count()) is drawn channel c's brick b, in `resident` and in the
// images (stacked along z), and summary_ranges holds channel c's at [c M, (c + 1) M) (M =
// summary_grid.block_count()).
struct LevelResidency {
  uint32_t level = 0;
  BrickGrid bricks{};
  BlockGrid summary_grid{};
  std::vector<uint32_t> summary_ranges;
  std::vector<uint8_t> resident;
  uint32_t channels = 1;
  size_t slots() const { return bricks.brick_count() * channels; }
};

// Bricks to bind (resident in `after` only) and to unbind (in `before` only), in index order.
struct ResidencyChange {
  std::vector<uint32_t> bind, unbind;
};
ResidencyChange residency_change(const std::vector<uint8_t>& before, const std::vector<uint8_t>& after);

}  // namespace sparsecast

namespace sparsecast {

// Multi-resolution stand-ins (issue 5): where the budget leaves fine bricks out, a coarser level
// of the pyramid stands in. For renderer block b with samples u in [b B, (b + 1) B] (the last
// block to d), the coarse level is sampled at u * scale (scale = 1 / 2^k), reading coarse texels
// [floor(b B scale - 1/2), floor(u_max scale - 1/2) + 1] (clamped): its footprint. With gradient
// effects a coarse sample also reads the coarse level at +-1 coarse voxel: `apron` (0 or 1) more
// coarse voxels on each side.
struct CoarseFootprint {
  uint32_t lo[3], hi[3];  // inclusive coarse voxel range
};
CoarseFootprint coarse_footprint(const BlockGrid& grid, uint32_t bx, uint32_t by, uint32_t bz, const Dims& coarse_dims,
                                 double scale, uint32_t apron = 0);
// The apron of a sample, in fine voxels (Effects::apron_voxels: 1, or 2 with gradients), for
// both levels of a multi-resolution plan: the fine level's apron, and one coarse voxel more of
// coarse footprint when gradients are read.
struct SampleApron {
  uint32_t fine = 1;
  uint32_t coarse() const { return fine > 1 ? 1u : 0u; }
};

struct MultiResolution {
  ResidencyPlan fine;                   // the fine level's plan (within budget - coarse reserve)
  std::vector<uint8_t> coarse_resident; // per coarse brick
  std::vector<uint8_t> coarse_reserve;  // coarse bricks any substituted block could need
  uint64_t coarse_bricks = 0, coarse_bytes = 0;
  uint64_t blocks_substituted = 0;      // renderer blocks that sample the coarse level
};
// Plans fine + coarse residency under one budget. First the coarse bricks that would be needed
// if every block were substituted are reserved (those whose blocks are occupied under the coarse
// ranges: coarse_ranges over coarse_grid, 4^3 summaries packed); the fine level gets the rest
// (nearest first). Then only the coarse bricks that the substituted blocks' footprints touch are
// kept. `prefix` is the table's opacity prefix (occupancy test). `fine_ranges` (optional, the
// fine level's ranges over `grid`): blocks empty at the fine level are never substituted (the
// dense image draws nothing there), so their coarse bricks are neither reserved nor kept; every
// other block's footprint is, whether or not the coarse means there are occupied.
MultiResolution plan_multires(const std::vector<uint8_t>& fine_needed, const BrickGrid& fine_bricks,
                              const std::vector<uint8_t>& fine_page_cost, const BlockGrid& grid,
                              const std::vector<uint32_t>& coarse_ranges, const BlockGrid& coarse_grid,
                              const BrickGrid& coarse_bricks, double scale, const std::vector<uint32_t>& prefix,
                              uint64_t page_bytes, uint64_t budget_bytes, const Vec3& eye,
                              const ViewRays* view = nullptr, SampleApron apron = {},
                              const std::vector<uint32_t>* fine_ranges = nullptr,
                              const std::vector<uint8_t>* reserve = nullptr);

// The reserve of plan_multires with fine ranges: per coarse brick, whether the footprint of a
// block occupied at the fine level (under `prefix`) touches it. Does not read the coarse level's
// summaries, so a planner can weigh a candidate stand-in before reading them; pass the result
// back to plan_multires as `reserve`.
std::vector<uint8_t> coarse_reserve(const std::vector<uint32_t>& fine_ranges, const std::vector<uint32_t>& prefix,
                                    const BlockGrid& grid, const BrickGrid& coarse_bricks, double scale,
                                    SampleApron apron = {});

// Renderer block ranges and LOD map for multi-resolution: fully fine-resident blocks keep the
// fine range (LOD 0); every other block has LOD 1 and the merged coarse range over its footprint
// when the footprint's coarse bricks are resident, else kBlockNotResident. `prefix` (optional, the
// table the plan was made for): blocks that are empty at the fine level under it stay LOD 0 and
// kBlockNotResident (drawn as the dense image draws them: not at all).
void multires_block_ranges(const std::vector<uint32_t>& fine_ranges, const BlockGrid& fine_summary_grid,
                           const BlockGrid& grid, const BrickGrid& fine_bricks, const std::vector<uint8_t>& fine_resident,
                           const std::vector<uint32_t>& coarse_ranges, const BlockGrid& coarse_grid,
                           const BrickGrid& coarse_bricks, const std::vector<uint8_t>& coarse_resident, double scale,
                           std::vector<uint32_t>& ranges, std::vector<uint8_t>& lod, SampleApron apron = {},
                           const std::vector<uint32_t>* prefix = nullptr);

// The same two, for levels held as LevelResidency (what VolumeRenderer keeps for every level).
inline std::vector<uint32_t> sparse_block_ranges(const LevelResidency& level, const BlockGrid& grid, uint32_t apron = 1) {
  return sparse_block_ranges(level.summary_ranges, level.summary_grid, grid, level.bricks, level.resident, apron);
}
// Several channels (level.channels > 1): channel c's ranges at [c blocks, (c + 1) blocks), each as
// sparse_block_ranges gives them from that channel's summaries and brick slots, except that a
// block whose apron touches a brick not bound for c gets shader::kChannelAbsent: channel c is not
// fetched there (whatever the table), the others still are. Where c needs that brick (it is
// occupied there) this leaves c out of the block; a plan that keeps every needed brick never does.
std::vector<uint32_t> channel_block_ranges(const LevelResidency& level, const BlockGrid& grid, uint32_t apron = 1);

inline void multires_block_ranges(const LevelResidency& fine, const LevelResidency& coarse, const BlockGrid& grid,
                                  double scale, std::vector<uint32_t>& ranges, std::vector<uint8_t>& lod,
                                  SampleApron apron = {}, const std::vector<uint32_t>* prefix = nullptr) {
  multires_block_ranges(fine.summary_ranges, fine.summary_grid, grid, fine.bricks, fine.resident, coarse.summary_ranges,
                        coarse.summary_grid, coarse.bricks, coarse.resident, scale, ranges, lod, apron, prefix);
}

}  // namespace sparsecast
