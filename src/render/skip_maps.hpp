#pragma once
// The empty-space-skipping maps of one block grid and the passes that build them, one class as
// VkVolume's ComputeDistanceMap: block value ranges in, the occupancy map (a block is occupied
// when the table has opacity anywhere in its range) and the Chebyshev distance map out. Two
// builders give the same bytes: on the device (occupancy.comp, then distance_pass.comp's three
// separable passes x, y, z) or on the host (core/distance_map.hpp: parallel occupancy, two
// vectorised raster sweeps) with one copy into the images. Auto takes the host on a CPU device
// (lavapipe runs the passes on the same cores, 10x slower than native code) and the device
// otherwise.
#include <cstdint>
#include <memory>
#include <vector>

#include "maps/block_grid.hpp"
#include "core/camera.hpp"
#include "gpu/buffer.hpp"
#include "gpu/compute_pipeline.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"

namespace sparsecast {

struct MapBuildTimes {
  double occupancy_ms = 0;  // occupancy pass (device: GPU timestamps; host: wall clock)
  double distance_ms = 0;   // the distance transform (host: wall clock, the copy into both images included)
};

enum class MapBuilder { Auto, Host, Device };

// The octants (bit o: octant o, bit j of o set = towards -j) that the rays of `rays` may take by
// the shader's rule (the signs of the ray direction; a zero step along an axis lets either side
// stand): per axis, the signs the direction takes over the image, its components being linear
// in the pixel's normalised coordinates (extremes at the corners), both where a corner is
// within 1e-6 of zero (the shader's float may round the other way).
uint8_t view_octants(const ViewRays& rays);
// The axis of a view's column runs: its forward direction's largest component (texel space).
// Any axis keeps skipping exact; the view's own makes the runs long for rays near it.
int column_axis(const ViewRays& rays);
// Whether a view's skips should also try the column runs along `axis` (RayCastParams flag
// kSpecColumnRuns; either way skipping is exact): where every ray's lateral slope (blocks across
// per block along the axis) is at most 1/8. The column is one block across, so a ray of slope s
// leaves it within 1/s blocks, and where that is short the octant's cube does as well and the
// second estimate only costs: measured on bench_peers' perspective views (slopes up to ~0.4)
// 0.92-1.0x with the runs, on Table 1's axis views 1.06-1.35x.
constexpr double kColumnRunMaxSlope = 1.0 / 8.0;
bool column_runs_pay(const ViewRays& rays, int axis);

class SkipMaps {
 public:
  // Builds the two pipelines (once: the images are given when the passes are recorded).
  SkipMaps(gpu::Context& context, VkSampler sampler, MapBuilder builder = MapBuilder::Auto);
  bool builds_on_host() const { return host_; }
  uint32_t channels() const { return channels_; }

  // New images for `grid` (block min/max from `ranges`, packed as pack_block_range; occupancy,
  // scratch and distance maps, kept in GENERAL). Several channels: channel c's ranges at
  // [c blocks, (c + 1) blocks) (occupancy_map_channels; built on the host), and build() takes
  // their prefixes one after another.
  // The ranges are taken (the host builder keeps them; the device builder uploads them).
  void reset(const BlockGrid& grid, std::vector<uint32_t> ranges);
  // New block ranges for the same grid (a residency change); the maps follow at the next build.
  void update_ranges(std::vector<uint32_t> ranges);
  bool ready() const { return occupancy_ != nullptr; }
  // Drops the images (a new volume is being uploaded: its grid may differ).
  void clear();

  // Both maps for the table whose opacity prefix sum is `prefix` (kLutSize + 1 uints); waits.
  MapBuildTimes build(const std::vector<uint32_t>& prefix);

  // Anisotropic skipping: the octant maps (core/distance_map.hpp, built on the host from the
  // occupancy map, one byte per block each), stacked along z in one R8_UINT image (octant o in
  // planes o d_z ..), and their column runs along one axis likewise in a second. Only the octants in `mask` (bit o: octant o;
  // view_octants gives a view's) are built, when a frame asks for them and the maps changed
  // since (build() only marks them stale, so frames of other modes never pay for them): a
  // view's rays mostly share one or two octants, so the staging buffer holds 2-4 bytes per
  // block rather than 16, and on lavapipe the image's untouched planes take no memory.
  // octants() is a 1x1x1 stand-in until the first.
  // With each octant's D its column runs along `column_axis` (core/distance_map.hpp
  // octant_column_runs); a view on another axis rebuilds the planes.
  bool octants_ready(uint8_t mask, int column_axis) const {
    return octants_ != nullptr && column_axis == column_axis_ && (octants_built_ & mask) == mask;
  }
  double build_octants(uint8_t mask, int column_axis);  // ms
  double octant_build_ms() const { return octant_ms_; }  // the last build_octants
  const gpu::Image& octants() const { return octants_ ? *octants_ : *octants_stand_in_; }
  const gpu::Image& columns() const { return columns_ ? *columns_ : *octants_stand_in_; }
  int octant_column_axis() const { return column_axis_ < 0 ? 2 : column_axis_; }  // 2 until the first build

  const gpu::Image& occupancy() const { return *occupancy_; }
  // Several channels: per block the channels a sample must fetch (bit c: channel c's table has
  // opacity in the block's range; occupancy_map_channels). One channel: the occupancy map (never read).
  const gpu::Image& channel_masks() const { return channel_masks_ ? *channel_masks_ : *occupancy_; }
  const gpu::Image& distance() const { return *distance_; }
  std::vector<uint8_t> read_occupancy() const { return read(*occupancy_); }
  std::vector<uint8_t> read_distance() const { return read(*distance_); }

 private:
  std::vector<uint8_t> read(const gpu::Image& image) const;
  MapBuildTimes build_on_device(const std::vector<uint32_t>& prefix);
  MapBuildTimes build_on_host(const std::vector<uint32_t>& prefix);

  gpu::Context& context_;
  VkSampler sampler_;
  bool prefers_host_;
  bool host_;  // prefers_host_, or several channels
  uint32_t channels_ = 1;
  BlockGrid grid_{};
  gpu::ComputePipeline occupancy_pass_, distance_pass_;  // one distance pipeline, three dispatches
  std::unique_ptr<gpu::Image> occupancy_, distance_, octants_, columns_, octants_stand_in_;
  uint8_t octants_built_ = 0;                   // bit o: octant o's plane holds the current maps
  double octant_ms_ = 0;
  int column_axis_ = -1;                        // the axis of the planes' column runs
  std::unique_ptr<gpu::Buffer> octant_staging_;
  // Device builder: the ranges as an image, the prefix buffer, the ping-pong image.
  std::unique_ptr<gpu::Image> block_minmax_, scratch_;
  std::unique_ptr<gpu::Buffer> prefix_;
  // Host builder: the ranges, and one staging buffer for both maps.
  std::vector<uint32_t> ranges_;
  std::vector<uint8_t> host_occupancy_, host_distance_, host_masks_;
  std::unique_ptr<gpu::Image> channel_masks_;
  std::unique_ptr<gpu::Buffer> staging_;
};

}  // namespace sparsecast
