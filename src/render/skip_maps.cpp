#include "render/skip_maps.hpp"

#include <cstring>
#include <stdexcept>

#include "core/error.hpp"
#include "distance_pass_spv.h"
#include "gpu/timestamp_pool.hpp"
#include "occupancy_spv.h"
#include "render/gpu_passes.hpp"
#include "shared_types.h"

namespace sparsecast {
namespace {

using render_detail::compute_barrier;
using render_detail::groups;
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

SkipMaps::SkipMaps(gpu::Context& context, VkSampler sampler)
    : context_(context),
      sampler_(sampler),
      occupancy_pass_(context, words(occupancy_spv), kOccupancyBindings, uint32_t(sizeof(shader::OccupancyParams))),
      distance_pass_(context, words(distance_pass_spv), kDistanceBindings, uint32_t(sizeof(shader::DistanceParams))) {}

void SkipMaps::reset(const BlockGrid& grid, const std::vector<uint32_t>& ranges) {
  grid_ = grid;
  const VkExtent3D extent{grid.map[0], grid.map[1], grid.map[2]};
  block_minmax_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R32_UINT, extent,
                                               VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  update_ranges(ranges);
  const VkImageUsageFlags usage = VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT;
  occupancy_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  scratch_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  distance_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, extent, usage);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    for (const auto* image : {occupancy_.get(), scratch_.get(), distance_.get()})
      image->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
}

void SkipMaps::clear() {
  block_minmax_.reset();
  occupancy_.reset();
  scratch_.reset();
  distance_.reset();
  grid_ = {};
}

void SkipMaps::update_ranges(const std::vector<uint32_t>& ranges) {
  if (!block_minmax_) throw Error("internal error: skip maps updated before they were made");
  if (ranges.size() != grid_.block_count()) throw Error("internal error: block ranges of the wrong size");
  const size_t map_slice = size_t(grid_.map[0]) * grid_.map[1];
  render_detail::upload_3d(context_, *block_minmax_, 4, [&](uint32_t z0, uint32_t count, void* dst) {
    std::memcpy(dst, ranges.data() + z0 * map_slice, count * map_slice * 4);
  }, VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL);
}

MapBuildTimes SkipMaps::build(const gpu::Buffer& prefix) {
  if (!block_minmax_) throw Error("internal error: skip maps built before they were made");
  gpu::TimestampPool timestamps(context_, 4);
  const shader::OccupancyParams occ{{grid_.map[0], grid_.map[1], grid_.map[2], 0}};
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    timestamps.record_reset(cmd);
    timestamps.record(cmd, 0, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
    occupancy_pass_.record(cmd,
                           gpu::Bindings()
                               .sampled_image(shader::kBindingOccMinMax, block_minmax_->view(), sampler_)
                               .buffer(shader::kBindingOccPrefix, prefix.handle(), prefix.size())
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
