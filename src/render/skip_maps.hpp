#pragma once
// The empty-space-skipping maps of one block grid and the two GPU passes that build them, one
// class as VkVolume's ComputeDistanceMap: block value ranges in, the occupancy map (occupancy.comp:
// a block is occupied when the table has opacity anywhere in its range) and the Chebyshev
// distance map (distance_pass.comp, three separable passes x, y, z) out.
#include <cstdint>
#include <memory>
#include <vector>

#include "core/block_grid.hpp"
#include "gpu/buffer.hpp"
#include "gpu/compute_pipeline.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"

namespace sparsecast {

struct MapBuildTimes {
  double occupancy_ms = 0;  // occupancy pass (GPU timestamps)
  double distance_ms = 0;   // the three distance-transform passes
};

class SkipMaps {
 public:
  // Builds the two pipelines (once: the images are given when the passes are recorded).
  SkipMaps(gpu::Context& context, VkSampler sampler);

  // New images for `grid` (block min/max from `ranges`, packed as pack_block_range; occupancy,
  // scratch and distance maps, kept in GENERAL).
  void reset(const BlockGrid& grid, const std::vector<uint32_t>& ranges);
  // New block ranges for the same grid (a residency change); the maps follow at the next build.
  void update_ranges(const std::vector<uint32_t>& ranges);
  bool ready() const { return block_minmax_ != nullptr; }
  // Drops the images (a new volume is being uploaded: its grid may differ).
  void clear();

  // Both passes for the table whose opacity prefix sum is `prefix` (kLutSize + 1 uints); waits.
  MapBuildTimes build(const gpu::Buffer& prefix);

  const gpu::Image& occupancy() const { return *occupancy_; }
  const gpu::Image& distance() const { return *distance_; }
  std::vector<uint8_t> read_occupancy() const { return read(*occupancy_); }
  std::vector<uint8_t> read_distance() const { return read(*distance_); }

 private:
  std::vector<uint8_t> read(const gpu::Image& image) const;

  gpu::Context& context_;
  VkSampler sampler_;
  BlockGrid grid_{};
  gpu::ComputePipeline occupancy_pass_, distance_pass_;  // one distance pipeline, three dispatches
  std::unique_ptr<gpu::Image> block_minmax_, occupancy_, scratch_, distance_;
};

}  // namespace sparsecast
