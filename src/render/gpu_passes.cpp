#include "render/gpu_passes.hpp"

#include <cmath>
#include <cstring>

#include <algorithm>

#include "gpu/buffer.hpp"

namespace sparsecast::render_detail {

void compute_barrier(VkCommandBuffer cmd) {
  VkMemoryBarrier barrier{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  barrier.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  barrier.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT |
                          VK_ACCESS_TRANSFER_READ_BIT | VK_ACCESS_TRANSFER_WRITE_BIT | VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                       VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT |
                           VK_PIPELINE_STAGE_HOST_BIT,
                       0, 1, &barrier, 0, nullptr, 0, nullptr);
}

void copy_to_whole_image(VkCommandBuffer cmd, VkBuffer buffer, VkDeviceSize offset, const gpu::Image& image) {
  VkBufferImageCopy region{};
  region.bufferOffset = offset;
  region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
  region.imageExtent = image.extent();
  vkCmdCopyBufferToImage(cmd, buffer, image.handle(), VK_IMAGE_LAYOUT_GENERAL, 1, &region);
}

std::unique_ptr<gpu::Image> make_host_map_image(const gpu::Context& context, VkFormat format, VkExtent3D extent) {
  auto image = std::make_unique<gpu::Image>(context, VK_IMAGE_TYPE_3D, format, extent,
                                            VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  context.submit_and_wait([&](VkCommandBuffer cmd) {
    image->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
  return image;
}

void upload_whole_image(const gpu::Context& context, std::unique_ptr<gpu::Buffer>& staging,
                        std::span<const uint8_t> bytes, const gpu::Image& image) {
  if (!staging) staging = std::make_unique<gpu::Buffer>(context, bytes.size(), VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  std::memcpy(staging->mapped(), bytes.data(), bytes.size());
  context.submit_and_wait([&](VkCommandBuffer cmd) {
    compute_barrier(cmd);
    copy_to_whole_image(cmd, staging->handle(), 0, image);
    compute_barrier(cmd);
  });
}

void upload_3d(const gpu::Context& context, const gpu::Image& image, size_t texel_bytes,
               const std::function<void(uint32_t, uint32_t, void*)>& fill,
               VkImageLayout final_layout) {
  const VkExtent3D e = image.extent();
  const size_t slice_bytes = size_t(e.width) * e.height * texel_bytes;
  const uint32_t slab = uint32_t(std::clamp<size_t>((64u << 20) / slice_bytes, 1, e.depth));
  gpu::Buffer staging(context, slice_bytes * slab, VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  context.submit_and_wait([&](VkCommandBuffer cmd) {
    image.transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL);
  });
  for (uint32_t z0 = 0; z0 < e.depth; z0 += slab) {
    const uint32_t count = std::min(slab, e.depth - z0);
    fill(z0, count, staging.mapped());
    context.submit_and_wait([&](VkCommandBuffer cmd) {
      VkBufferImageCopy region{};
      region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
      region.imageOffset = {0, 0, int32_t(z0)};
      region.imageExtent = {e.width, e.height, count};
      vkCmdCopyBufferToImage(cmd, staging.handle(), image.handle(),
                             VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &region);
    });
  }
  context.submit_and_wait([&](VkCommandBuffer cmd) {
    image.transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, final_layout);
  });
}


// Layout transition of a whole colour image with the given memory dependency.
void image_barrier(VkCommandBuffer cmd, VkImage image, VkImageLayout from, VkImageLayout to, VkAccessFlags src_access,
                   VkAccessFlags dst_access, VkPipelineStageFlags src_stage, VkPipelineStageFlags dst_stage) {
  VkImageMemoryBarrier barrier{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
  barrier.srcAccessMask = src_access;
  barrier.dstAccessMask = dst_access;
  barrier.oldLayout = from;
  barrier.newLayout = to;
  barrier.srcQueueFamilyIndex = barrier.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
  barrier.image = image;
  barrier.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
  vkCmdPipelineBarrier(cmd, src_stage, dst_stage, 0, 0, nullptr, 0, nullptr, 1, &barrier);
}

// A freshly created sparse volume image, ready for the ray caster (nothing bound yet).
void prepare_volume_image(VkCommandBuffer cmd, VkImage image) {
  image_barrier(cmd, image, VK_IMAGE_LAYOUT_UNDEFINED, kVolumeImageLayout, 0,
                VK_ACCESS_SHADER_READ_BIT, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT);
}

// Copies regions of `staging` into a sparse volume image, keeping its layout around the copy.
void copy_into_volume_image(VkCommandBuffer cmd, VkBuffer staging, VkImage image, const std::vector<VkBufferImageCopy>& regions) {
  image_barrier(cmd, image, kVolumeImageLayout, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL,
                VK_ACCESS_SHADER_READ_BIT, VK_ACCESS_TRANSFER_WRITE_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT,
                VK_PIPELINE_STAGE_TRANSFER_BIT);
  vkCmdCopyBufferToImage(cmd, staging, image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, uint32_t(regions.size()),
                         regions.data());
  image_barrier(cmd, image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, kVolumeImageLayout,
                VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_SHADER_READ_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT,
                VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT);
}

}  // namespace sparsecast::render_detail
