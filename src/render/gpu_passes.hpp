#pragma once
// Small pieces shared by the render room's GPU passes (VolumeRenderer, SkipMaps).
#include <vulkan/vulkan.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "gpu/buffer.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"

namespace sparsecast::render_detail {

template <size_t N>
std::span<const uint32_t> words(const uint32_t (&spirv)[N]) {
  return {spirv, N};
}

// Workgroups of `size` that cover n items.
inline uint32_t groups(uint32_t n, uint32_t size) { return (n + size - 1) / size; }

// Shader and transfer writes before later shader, transfer and host reads.
void compute_barrier(VkCommandBuffer cmd);

// Records a copy of a whole (single-level, colour) image's texels from `buffer` at `offset`,
// tightly packed, into the image in GENERAL.
void copy_to_whole_image(VkCommandBuffer cmd, VkBuffer buffer, VkDeviceSize offset, const gpu::Image& image);

// A 3D storage image for maps built on the host (copy destination), in GENERAL.
std::unique_ptr<gpu::Image> make_host_map_image(const gpu::Context& context, VkFormat format, VkExtent3D extent);
// Copies host bytes (the whole image's texels, tightly packed) into `image` in GENERAL through
// `staging`, made on first use and kept (fresh memory's page faults cost more than the copy),
// between barriers that order the copy after the frames that read the old texels and before the
// next. Waits.
void upload_whole_image(const gpu::Context& context, std::unique_ptr<gpu::Buffer>& staging,
                        std::span<const uint8_t> bytes, const gpu::Image& image);

// Uploads a 3D image slab by slab through a staging buffer of at most ~64 MiB; fill(z0, count,
// dst) writes `count` slices starting at z0. Leaves the image in `final_layout`.
void upload_3d(const gpu::Context& context, const gpu::Image& image, size_t texel_bytes,
               const std::function<void(uint32_t, uint32_t, void*)>& fill, VkImageLayout final_layout);

// The volume images (dense, sparse and the coarse stand-in) are storage images read with
// imageLoad: on lavapipe that is 1.9x the speed of texelFetch through a sampler, with the same
// bits (../shared/docs/lavapipe-perf.md); storage images live in the GENERAL layout.
// Sampled too: the linear filter reads them through a sampler (in GENERAL as well).
inline constexpr VkImageUsageFlags kVolumeImageUsage = VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_SAMPLED_BIT |
                                                       VK_IMAGE_USAGE_TRANSFER_DST_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT;
inline constexpr VkImageLayout kVolumeImageLayout = VK_IMAGE_LAYOUT_GENERAL;

// Layout transition of a whole colour image with the given memory dependency.
void image_barrier(VkCommandBuffer cmd, VkImage image, VkImageLayout from, VkImageLayout to, VkAccessFlags src_access,
                   VkAccessFlags dst_access, VkPipelineStageFlags src_stage, VkPipelineStageFlags dst_stage);
// A freshly created sparse volume image, ready for the ray caster (nothing bound yet).
void prepare_volume_image(VkCommandBuffer cmd, VkImage image);
// Copies regions of `staging` into a sparse volume image, keeping its layout around the copy.
void copy_into_volume_image(VkCommandBuffer cmd, VkBuffer staging, VkImage image, const std::vector<VkBufferImageCopy>& regions);

}  // namespace sparsecast::render_detail
