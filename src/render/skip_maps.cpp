#include "render/skip_maps.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include "maps/distance_map.hpp"
#include "util/error.hpp"
#include "util/huge_pages.hpp"
#include "distance_pass_spv.h"
#include "gpu/timestamp_pool.hpp"
#include "occupancy_spv.h"
#include "render/gpu_passes.hpp"
#include "shared_types.h"

namespace sparsecast {
namespace {

using render_detail::compute_barrier;
using render_detail::copy_to_whole_image;
using render_detail::groups;
using render_detail::make_host_map_image;
using render_detail::words;

constexpr VkDescriptorType kOccupancyBindings[] = {
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,  // kBindingOccMinMax
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingOccPrefix
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingOccOutput
};
static_assert(shader::kBindingOccMinMax == 0 && shader::kBindingOccPrefix == 1 &&
              shader::kBindingOccOutput == 2);
constexpr VkDescriptorType kDistanceBindings[] = {
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,  // kBindingDistInput
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,  // kBindingDistOutput
};
static_assert(shader::kBindingDistInput == 0 && shader::kBindingDistOutput == 1);

}  // namespace

SkipMaps::SkipMaps(gpu::Context& context, VkSampler sampler, MapBuilder builder)
    : context_(context),
      sampler_(sampler),
      prefers_host_(builder == MapBuilder::Host || (builder == MapBuilder::Auto && context.is_cpu_device())),
      host_(prefers_host_),
      occupancy_pass_(context, words(occupancy_spv), kOccupancyBindings, uint32_t(sizeof(shader::OccupancyParams))),
      distance_pass_(context, words(distance_pass_spv), kDistanceBindings, uint32_t(sizeof(shader::DistanceParams))) {}

void SkipMaps::reset(const BlockGrid& grid, std::vector<uint32_t> ranges) {
  clear();
  grid_ = grid;
  if (grid.block_count() == 0 || ranges.size() % grid.block_count() != 0)
    throw Error("internal error: block ranges of the wrong size");
  channels_ = uint32_t(ranges.size() / grid.block_count());
  // Several channels' occupancy is built on the host (occupancy_map_channels): the device pass
  // reads one range image.
  host_ = prefers_host_ || channels_ > 1;
  const VkExtent3D extent{grid.map[0], grid.map[1], grid.map[2]};
  const VkImageUsageFlags usage = VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_SAMPLED_BIT |
                                  VK_IMAGE_USAGE_TRANSFER_SRC_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT;
  occupancy_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  distance_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  if (host_) {
    // Occupancy, distance and (several channels) the channel masks.
    staging_ = std::make_unique<gpu::Buffer>(context_, (channels_ > 1 ? 3 : 2) * grid.block_count(),
                                             VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
    if (channels_ > 1) channel_masks_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  } else {
    block_minmax_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R32_UINT, extent,
                                                 VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
    scratch_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
    if (!prefix_) {
      prefix_ = std::make_unique<gpu::Buffer>(context_, sizeof(uint32_t) * (shader::kLutSize + 1),
                                              VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
    }
  }
  octants_stand_in_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, VkExtent3D{1, 1, 1},
                                                   VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  update_ranges(std::move(ranges));
  // The maps start cleared (0: occupied, distance 0, until the first build). On the host
  // builder, the buffers are touched here once, so that fresh memory's page faults (on lavapipe
  // the images' too: ~150 ms for this grid's 26 MB on a VM) are paid at upload, not per build.
  if (host_) {
    assign_huge(host_occupancy_, grid.block_count(), uint8_t(0));
    assign_huge(host_distance_, grid.block_count(), uint8_t(0));
    std::memset(staging_->mapped(), 0, staging_->size());
  }
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    const VkClearColorValue zero{};
    const VkImageSubresourceRange all{VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
    for (const auto* image : {occupancy_.get(), distance_.get(), scratch_.get(), octants_stand_in_.get(), channel_masks_.get()}) {
      if (!image) continue;
      image->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
      vkCmdClearColorImage(cmd, image->handle(), VK_IMAGE_LAYOUT_GENERAL, &zero, 1, &all);
    }
    compute_barrier(cmd);
  });
}

void SkipMaps::clear() {
  octants_.reset();
  columns_.reset();
  octant_staging_.reset();
  octants_built_ = 0;
  octants_stand_in_.reset();
  block_minmax_.reset();
  occupancy_.reset();
  scratch_.reset();
  distance_.reset();
  staging_.reset();
  channel_masks_.reset();
  host_masks_ = {};
  ranges_ = {};
  host_occupancy_ = {};
  host_distance_ = {};
  grid_ = {};
}

void SkipMaps::update_ranges(std::vector<uint32_t> ranges) {
  if (!occupancy_) throw Error("internal error: skip maps updated before they were made");
  if (ranges.size() != grid_.block_count() * channels_) throw Error("internal error: block ranges of the wrong size");
  if (host_) {
    ranges_ = std::move(ranges);  // moved, not copied: 4 bytes per block (52 MB at B = 1 for 13 M blocks)
    return;
  }
  const size_t map_slice = size_t(grid_.map[0]) * grid_.map[1];
  render_detail::upload_3d(context_, *block_minmax_, 4, [&](uint32_t z0, uint32_t count, void* dst) {
    std::memcpy(dst, ranges.data() + z0 * map_slice, count * map_slice * 4);
  }, VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL);
}

MapBuildTimes SkipMaps::build(const std::vector<uint32_t>& prefix) {
  if (!occupancy_) throw Error("internal error: skip maps built before they were made");
  if (prefix.size() != (shader::kLutSize + 1) * size_t(channels_))
    throw Error("internal error: opacity prefix of the wrong size");
  octants_built_ = 0;
  return host_ ? build_on_host(prefix) : build_on_device(prefix);
}

namespace {
// Direction of the ray through image corner `corner` (bits: +right, +up); an orthographic view's
// rays all take `forward`. The direction's components are linear in the pixel's normalised
// coordinates, so their extremes over the image are at these corners.
Vec3 corner_direction(const ViewRays& rays, int corner) {
  if (rays.ortho) return rays.forward;
  return rays.forward + rays.right * (corner & 1 ? 1.0 : -1.0) + rays.up * (corner & 2 ? 1.0 : -1.0);
}
}  // namespace

uint8_t view_octants(const ViewRays& rays) {
  bool negative[3] = {false, false, false}, positive[3] = {false, false, false};
  const double scale = 1e-6 * (length(rays.forward) + (rays.ortho ? 0.0 : length(rays.right) + length(rays.up)));
  for (int corner = 0; corner < 4; ++corner) {
    const Vec3 d = corner_direction(rays, corner);
    const double c[3] = {d.x, d.y, d.z};
    for (int j = 0; j < 3; ++j) {
      // An orthographic view's zero component stays +-0 in the shader (the float of 0, times
      // normalize's factor), which is not < 0: only the positive side (an axis-aligned view takes
      // one octant, not four).
      const bool exact_zero = rays.ortho && c[j] == 0.0;
      negative[j] = negative[j] || (c[j] < scale && !exact_zero);
      positive[j] = positive[j] || c[j] > -scale;
    }
  }
  uint8_t mask = 0;
  for (int o = 0; o < 8; ++o) {
    bool possible = true;
    for (int j = 0; j < 3; ++j) possible = possible && ((o >> j) & 1 ? negative[j] : positive[j]);
    if (possible) mask |= uint8_t(1u << o);
  }
  return mask;
}

int column_axis(const ViewRays& rays) {
  const double f[3] = {std::abs(rays.forward.x), std::abs(rays.forward.y), std::abs(rays.forward.z)};
  return f[2] >= f[0] && f[2] >= f[1] ? 2 : f[1] >= f[0] ? 1 : 0;
}

bool column_runs_pay(const ViewRays& rays, int axis) {
  double slope = 0;
  for (int corner = 0; corner < 4; ++corner) {
    const Vec3 d = corner_direction(rays, corner);
    const double c[3] = {std::abs(d.x), std::abs(d.y), std::abs(d.z)};
    if (!(c[axis] > 0)) return false;
    for (int j = 0; j < 3; ++j)
      if (j != axis) slope = std::max(slope, c[j] / c[axis]);
  }
  return slope <= kColumnRunMaxSlope;
}

double SkipMaps::build_octants(uint8_t mask, int column_axis) {
  if (!occupancy_) throw Error("internal error: octant maps built before the maps were made");
  const uint32_t limit = context_.properties().limits.maxImageDimension3D;
  if (uint64_t(8) * grid_.map[2] > limit)
    throw Error("--ess anisotropic stacks its 8 octant maps along z: 8 x " + std::to_string(grid_.map[2]) +
                " blocks exceed the device's 3D image size of " + std::to_string(limit) + " (use a larger --block)");
  if (column_axis < 0 || column_axis > 2) throw Error("internal error: column axis out of range");
  const auto t0 = std::chrono::steady_clock::now();
  if (column_axis != column_axis_) octants_built_ = 0;  // every plane's runs are along the old axis
  column_axis_ = column_axis;
  std::vector<uint8_t> device_occupancy;
  if (!host_) device_occupancy = read_occupancy();
  const std::vector<uint8_t>& occupancy = host_ ? host_occupancy_ : device_occupancy;
  // One byte read per map sample, as the Chebyshev map's (an RG32_UINT texel with the 8 side by
  // side made each read 8 bytes, and B = 1 slower than Chebyshev skipping); the column runs in
  // their own image, read only where they pay.
  const VkExtent3D stacked{grid_.map[0], grid_.map[1], 8 * grid_.map[2]};
  if (!octants_) octants_ = make_host_map_image(context_, VK_FORMAT_R8_UINT, stacked);
  if (!columns_) columns_ = make_host_map_image(context_, VK_FORMAT_R8_UINT, stacked);
  const size_t n = grid_.block_count();
  std::vector<int> missing;
  for (int o = 0; o < 8; ++o)
    if ((mask >> o & 1) && !(octants_built_ >> o & 1)) missing.push_back(o);
  // Each octant swept in host memory (huge pages: few faults when it is made again), copied into
  // the staging buffer and let go; the staging buffer is kept for the next build (its 4 KiB
  // pages' faults cost more than the sweep on a VM).
  if (!missing.empty() && (!octant_staging_ || octant_staging_->size() < missing.size() * 2 * n))
    octant_staging_ = std::make_unique<gpu::Buffer>(context_, missing.size() * 2 * n, VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  tbb::parallel_for(size_t(0), missing.size(), [&](size_t k) {
    std::vector<uint8_t> map;
    assign_huge(map, n, uint8_t(0));
    octant_distance_map(occupancy, grid_.map, missing[k], map.data());
    uint8_t* staged = static_cast<uint8_t*>(octant_staging_->mapped()) + k * 2 * n;  // D, then R
    std::memcpy(staged, map.data(), n);
    // The runs are written once each, straight into the kept staging (the sweep above works in
    // place over many passes, hence its huge-page array).
    octant_column_runs(occupancy, grid_.map, missing[k], column_axis, staged + n);
  });
  if (!missing.empty()) {
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      compute_barrier(cmd);
      for (size_t k = 0; k < missing.size(); ++k) {
        VkBufferImageCopy region{};
        region.bufferOffset = k * 2 * n;
        region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
        region.imageOffset = {0, 0, int32_t(uint32_t(missing[k]) * grid_.map[2])};
        region.imageExtent = {grid_.map[0], grid_.map[1], grid_.map[2]};
        vkCmdCopyBufferToImage(cmd, octant_staging_->handle(), octants_->handle(), VK_IMAGE_LAYOUT_GENERAL, 1, &region);
        region.bufferOffset += n;
        vkCmdCopyBufferToImage(cmd, octant_staging_->handle(), columns_->handle(), VK_IMAGE_LAYOUT_GENERAL, 1, &region);
      }
      compute_barrier(cmd);
    });
  }
  for (int o : missing) octants_built_ |= uint8_t(1u << o);
  octant_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return octant_ms_;
}

MapBuildTimes SkipMaps::build_on_host(const std::vector<uint32_t>& prefix) {
  using Clock = std::chrono::steady_clock;
  const auto ms = [](Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); };
  const auto t0 = Clock::now();
  occupancy_map_channels(ranges_, prefix, host_occupancy_, channels_ > 1 ? &host_masks_ : nullptr);
  const auto t1 = Clock::now();
  chebyshev_distance_map(host_occupancy_, grid_.map, host_distance_);
  const size_t n = grid_.block_count();
  auto* staging = static_cast<uint8_t*>(staging_->mapped());
  std::memcpy(staging, host_occupancy_.data(), n);
  std::memcpy(staging + n, host_distance_.data(), n);
  if (channel_masks_) std::memcpy(staging + 2 * n, host_masks_.data(), n);
  // Both images stay in GENERAL (a valid copy destination); the barriers order the copy after
  // the frames that read the old maps and before the frames that read the new ones.
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    compute_barrier(cmd);
    copy_to_whole_image(cmd, staging_->handle(), 0, *occupancy_);
    copy_to_whole_image(cmd, staging_->handle(), n, *distance_);
    if (channel_masks_) copy_to_whole_image(cmd, staging_->handle(), 2 * n, *channel_masks_);
    compute_barrier(cmd);
  });
  return {ms(t1 - t0), ms(Clock::now() - t1)};
}

MapBuildTimes SkipMaps::build_on_device(const std::vector<uint32_t>& prefix) {
  std::memcpy(prefix_->mapped(), prefix.data(), prefix_->size());
  gpu::TimestampPool timestamps(context_, 4);
  const shader::OccupancyParams occ{{grid_.map[0], grid_.map[1], grid_.map[2], 0}};
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    timestamps.record_reset(cmd);
    timestamps.record(cmd, 0, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
    occupancy_pass_.record(cmd,
                           gpu::Bindings()
                               .sampled_image(shader::kBindingOccMinMax, block_minmax_->view(), sampler_)
                               .buffer(shader::kBindingOccPrefix, prefix_->handle(), prefix_->size())
                               .storage_image(shader::kBindingOccOutput, occupancy_->view()),
                           &occ);
    vkCmdDispatch(cmd, groups(grid_.map[0], shader::kOccupancyLocalSize),
                  groups(grid_.map[1], shader::kOccupancyLocalSize),
                  groups(grid_.map[2], shader::kOccupancyLocalSize));
    compute_barrier(cmd);
    timestamps.record(cmd, 1, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT);
    timestamps.record(cmd, 2, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
    // Ping-pong so that the z pass ends in distance_: x: occupancy -> distance, y: distance ->
    // scratch, z: scratch -> distance.
    const gpu::Image* sources[3] = {occupancy_.get(), distance_.get(), scratch_.get()};
    const gpu::Image* targets[3] = {distance_.get(), scratch_.get(), distance_.get()};
    for (uint32_t axis = 0; axis < 3; ++axis) {
      const shader::DistanceParams dp{{grid_.map[0], grid_.map[1], grid_.map[2], 0},
                                      {axis, axis == 0 ? 1u : 0u, 0, 0}};
      const uint32_t rows = uint32_t(grid_.block_count() / grid_.map[axis]);
      distance_pass_.record(cmd,
                            gpu::Bindings()
                                .storage_image(shader::kBindingDistInput, sources[axis]->view())
                                .storage_image(shader::kBindingDistOutput, targets[axis]->view()),
                            &dp);
      vkCmdDispatch(cmd, groups(rows, shader::kDistanceLocalSize), 1, 1);
      compute_barrier(cmd);
    }
    timestamps.record(cmd, 3, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT);
  });
  const auto ms = timestamps.read_pair_durations_ms();
  return {ms[0], ms[1]};
}

std::vector<uint8_t> SkipMaps::read(const gpu::Image& image) const {
  gpu::Buffer buffer(context_, grid_.block_count(), VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    compute_barrier(cmd);
    VkBufferImageCopy region{};
    region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    region.imageExtent = image.extent();
    vkCmdCopyImageToBuffer(cmd, image.handle(), VK_IMAGE_LAYOUT_GENERAL, buffer.handle(), 1, &region);
    compute_barrier(cmd);
  });
  const auto* bytes = static_cast<const uint8_t*>(buffer.mapped());
  return {bytes, bytes + grid_.block_count()};
}

}  // namespace sparsecast
