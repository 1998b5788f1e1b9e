#include "render/volume_renderer.hpp"

#include <algorithm>
#include <cstring>

#include "core/error.hpp"
#include "gpu/timestamp_pool.hpp"
#include "gpu/vk_check.hpp"
#include "raycast_spv.h"

namespace sparsecast {
namespace {

VkFormat texture_format(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return VK_FORMAT_R8_UNORM;
    case VoxelType::UInt16:
    case VoxelType::Int16: return VK_FORMAT_R16_UNORM;
    case VoxelType::Float32: return VK_FORMAT_R32_SFLOAT;
  }
  return VK_FORMAT_R8_UNORM;
}

constexpr VkDescriptorType kBindings[] = {
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,  // kBindingVolume
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingLut
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingOutput
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingCounters
};
static_assert(shader::kBindingVolume == 0 && shader::kBindingLut == 1 &&
              shader::kBindingOutput == 2 && shader::kBindingCounters == 3);

shader::vec4 v4(Vec3 v, double w = 0.0) { return {float(v.x), float(v.y), float(v.z), float(w)}; }

void compute_barrier(VkCommandBuffer cmd) {
  VkMemoryBarrier barrier{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  barrier.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  barrier.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT |
                          VK_ACCESS_TRANSFER_READ_BIT | VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                       VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT |
                           VK_PIPELINE_STAGE_HOST_BIT,
                       0, 1, &barrier, 0, nullptr, 0, nullptr);
}

}  // namespace

shader::RayCastParams make_raycast_params(const VolumeInfo& volume, const ViewRays& rays,
                                          const ValueMapping& mapping,
                                          const RenderSettings& settings) {
  validate(settings);
  shader::RayCastParams p{};
  const Vec3 dims{double(volume.dims[0]), double(volume.dims[1]), double(volume.dims[2])};
  p.eye = v4(rays.eye);
  p.forward = v4(rays.forward);
  p.right = v4(rays.right);
  p.up = v4(rays.up);
  p.dims = v4(dims, max_component(dims));
  p.value_map = {float(mapping.scale), float(mapping.offset), float(settings.sampling),
                 float(settings.ert_threshold)};
  p.image_size = {settings.width, settings.height, 0u, rays.ortho ? shader::kFlagOrthographic : 0u};
  return p;
}

VolumeRenderer::VolumeRenderer(gpu::Context& context) : context_(context) {
  VkSamplerCreateInfo info{VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO};
  info.magFilter = info.minFilter = VK_FILTER_NEAREST;  // texelFetch ignores it; kept explicit
  info.addressModeU = info.addressModeV = info.addressModeW = VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE;
  gpu::check_vk(vkCreateSampler(context_.device(), &info, nullptr, &sampler_), "vkCreateSampler");
  lut_ = std::make_unique<gpu::Buffer>(context_, sizeof(float) * 4 * shader::kLutSize,
                                       VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  std::memset(lut_->mapped(), 0, lut_->size());
  counters_ = std::make_unique<gpu::Buffer>(context_, sizeof(uint32_t) * shader::kCounterCount,
                                            VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
}

VolumeRenderer::~VolumeRenderer() {
  vkDeviceWaitIdle(context_.device());
  pipelines_.clear();
  if (sampler_) vkDestroySampler(context_.device(), sampler_, nullptr);
}

void VolumeRenderer::upload_volume(const DenseVolume& volume) {
  const auto& dims = volume.info.dims;
  const uint32_t limit = context_.properties().limits.maxImageDimension3D;
  if (dims[0] > limit || dims[1] > limit || dims[2] > limit)
    throw Error("volume " + format_dims(dims) + " exceeds the device's 3D image limit of " +
                std::to_string(limit) + " per axis (brick files with sparse residency lift this)");
  info_ = volume.info;
  volume_ = std::make_unique<gpu::Image>(
      context_, VK_IMAGE_TYPE_3D, texture_format(volume.info.type),
      VkExtent3D{dims[0], dims[1], dims[2]},
      VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);

  // Upload slab by slab through a bounded staging buffer (at most ~64 MiB at a time).
  const size_t slice_bytes = size_t(dims[0]) * dims[1] * voxel_size(volume.info.type);
  const uint32_t slab = uint32_t(std::clamp<size_t>((64u << 20) / slice_bytes, 1, dims[2]));
  gpu::Buffer staging(context_, slice_bytes * slab, VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    volume_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL);
  });
  for (uint32_t z0 = 0; z0 < dims[2]; z0 += slab) {
    const uint32_t count = std::min(slab, dims[2] - z0);
    const uint8_t* src = volume.data.data() + size_t(z0) * slice_bytes;
    const size_t bytes = size_t(count) * slice_bytes;
    if (volume.info.type == VoxelType::Int16) {
      // Stored biased by +32768 in R16_UNORM (see texel_value): flipping the sign bit does it.
      auto* dst = static_cast<uint16_t*>(staging.mapped());
      const auto* s16 = reinterpret_cast<const uint16_t*>(src);
      for (size_t i = 0; i < bytes / 2; ++i) dst[i] = uint16_t(s16[i] ^ 0x8000u);
    } else {
      std::memcpy(staging.mapped(), src, bytes);
    }
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      VkBufferImageCopy region{};
      region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
      region.imageOffset = {0, 0, int32_t(z0)};
      region.imageExtent = {dims[0], dims[1], count};
      vkCmdCopyBufferToImage(cmd, staging.handle(), volume_->handle(),
                             VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &region);
    });
  }
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    volume_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL,
                        VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL);
  });
  for (auto& [key, p] : pipelines_) p->bind_sampled_image(shader::kBindingVolume, volume_->view(), sampler_);
}

void VolumeRenderer::set_lut(const std::vector<float>& lut) {
  if (lut.size() != 4 * size_t(shader::kLutSize)) throw Error("transfer-function table has the wrong size");
  std::memcpy(lut_->mapped(), lut.data(), lut_->size());
}

const gpu::ComputePipeline& VolumeRenderer::pipeline(bool count_samples, bool ert) {
  auto& slot = pipelines_[{count_samples, ert}];
  if (!slot) {
    const gpu::SpecializationValue spec[] = {
        {shader::kSpecCountSamples, count_samples ? 1u : 0u},
        {shader::kSpecEarlyRayTermination, ert ? 1u : 0u}};
    slot = std::make_unique<gpu::ComputePipeline>(
        context_, std::span<const uint32_t>(raycast_spv, sizeof(raycast_spv) / sizeof(uint32_t)),
        kBindings, uint32_t(sizeof(shader::RayCastParams)), spec);
    slot->bind_buffer(shader::kBindingLut, lut_->handle(), lut_->size());
    slot->bind_buffer(shader::kBindingCounters, counters_->handle(), counters_->size());
    if (volume_) slot->bind_sampled_image(shader::kBindingVolume, volume_->view(), sampler_);
    if (output_) slot->bind_storage_image(shader::kBindingOutput, output_->view());
  }
  return *slot;
}

void VolumeRenderer::ensure_output(unsigned width, unsigned height) {
  if (output_ && output_->extent().width == width && output_->extent().height == height) return;
  vkDeviceWaitIdle(context_.device());
  output_ = std::make_unique<gpu::Image>(
      context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R32G32B32A32_SFLOAT, VkExtent3D{width, height, 1},
      VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT);
  readback_ = std::make_unique<gpu::Buffer>(context_, VkDeviceSize(width) * height * 16,
                                            VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    output_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
  for (auto& [key, p] : pipelines_) p->bind_storage_image(shader::kBindingOutput, output_->view());
}

void VolumeRenderer::record_frame(VkCommandBuffer cmd, const gpu::ComputePipeline& p,
                                  const shader::RayCastParams& params) const {
  p.record_bind(cmd, &params);
  vkCmdDispatch(cmd, (params.image_size.x + shader::kRayCastLocalSizeX - 1) / shader::kRayCastLocalSizeX,
                (params.image_size.y + shader::kRayCastLocalSizeY - 1) / shader::kRayCastLocalSizeY, 1);
  compute_barrier(cmd);
}

ImageRGBA VolumeRenderer::render(const ViewRays& rays, const ValueMapping& mapping,
                                 const RenderSettings& s) {
  if (!volume_) throw Error("no volume uploaded");
  const auto params = make_raycast_params(info_, rays, mapping, s);
  ensure_output(s.width, s.height);
  const auto& p = pipeline(false, s.early_ray_termination);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    record_frame(cmd, p, params);
    VkBufferImageCopy region{};
    region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    region.imageExtent = {s.width, s.height, 1};
    output_->transition(cmd, VK_IMAGE_LAYOUT_GENERAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    vkCmdCopyImageToBuffer(cmd, output_->handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                           readback_->handle(), 1, &region);
    output_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_IMAGE_LAYOUT_GENERAL);
    compute_barrier(cmd);
  });
  ImageRGBA image(s.width, s.height);
  std::memcpy(image.pixels.data(), readback_->mapped(), image.pixels.size() * sizeof(float));
  return image;
}

std::vector<double> VolumeRenderer::time_frames(const ViewRays& rays, const ValueMapping& mapping,
                                                const RenderSettings& s, unsigned frames) {
  if (!volume_) throw Error("no volume uploaded");
  const auto params = make_raycast_params(info_, rays, mapping, s);
  ensure_output(s.width, s.height);
  const auto& p = pipeline(false, s.early_ray_termination);
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record_frame(cmd, p, params); });  // warm-up
  gpu::TimestampPool timestamps(context_, 2 * frames);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    timestamps.record_reset(cmd);
    for (unsigned f = 0; f < frames; ++f) {
      timestamps.record(cmd, 2 * f, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
      record_frame(cmd, p, params);
      timestamps.record(cmd, 2 * f + 1, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT);
    }
  });
  return timestamps.read_pair_durations_ms();
}

uint64_t VolumeRenderer::count_samples(const ViewRays& rays, const ValueMapping& mapping,
                                       const RenderSettings& s) {
  if (!volume_) throw Error("no volume uploaded");
  const auto params = make_raycast_params(info_, rays, mapping, s);
  ensure_output(s.width, s.height);
  const auto& p = pipeline(true, s.early_ray_termination);
  std::memset(counters_->mapped(), 0, counters_->size());
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record_frame(cmd, p, params); });
  const auto* counters = static_cast<const uint32_t*>(counters_->mapped());
  return (uint64_t(counters[shader::kCounterVolumeSamplesHigh]) << 32) |
         counters[shader::kCounterVolumeSamplesLow];
}

}  // namespace sparsecast
