#include "render/gpu_passes.hpp"

#include <algorithm>

#include "gpu/buffer.hpp"

namespace sparsecast::render_detail {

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


}  // namespace sparsecast::render_detail
