#include "gpu/sparse_image.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <string>

#include "util/error.hpp"
#include "gpu/buffer.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {

SparseImage::SparseImage(const Context& context, VkFormat format, VkExtent3D extent, VkImageUsageFlags usage)
    : context_(context), device_(context.device()), extent_(extent) {
  if (!context.has_sparse())
    throw Error("the Vulkan device has no sparse residency for 3D images (lavapipe needs Mesa >= 24.2)");
  const VkImageCreateFlags flags = VK_IMAGE_CREATE_SPARSE_BINDING_BIT | VK_IMAGE_CREATE_SPARSE_RESIDENCY_BIT;
  image_ = create_checked_image(context, VK_IMAGE_TYPE_3D, format, extent, usage, flags,
                                "the Vulkan device has no sparse 3D images of this format");
  try {
    uint32_t count = 0;
    vkGetImageSparseMemoryRequirements(device_, image_, &count, nullptr);
    std::vector<VkSparseImageMemoryRequirements> reqs(count);
    vkGetImageSparseMemoryRequirements(device_, image_, &count, reqs.data());
    const auto color = std::find_if(reqs.begin(), reqs.end(), [](const auto& r) {
      return (r.formatProperties.aspectMask & VK_IMAGE_ASPECT_COLOR_BIT) != 0;
    });
    if (color == reqs.end()) throw Error("the sparse image reports no colour page shape");
    if (color->imageMipTailFirstLod == 0)
      throw Error("the sparse image puts level 0 in a mip tail (image smaller than one page?)");
    page_ = color->formatProperties.imageGranularity;
    VkMemoryRequirements mem;
    vkGetImageMemoryRequirements(device_, image_, &mem);
    page_bytes_ = mem.alignment;
    memory_type_ = context.find_memory_type(mem.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
    VkPhysicalDeviceMemoryProperties props;
    vkGetPhysicalDeviceMemoryProperties(context.physical_device(), &props);
    const VkMemoryPropertyFlags host = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
    host_coherent_ = (props.memoryTypes[memory_type_].propertyFlags & host) == host;
    pages_[0] = (extent.width + page_.width - 1) / page_.width;
    pages_[1] = (extent.height + page_.height - 1) / page_.height;
    pages_[2] = (extent.depth + page_.depth - 1) / page_.depth;
    slot_.assign(size_t(pages_[0]) * pages_[1] * pages_[2], -1);
    view_ = create_color_view(device_, image_, VK_IMAGE_VIEW_TYPE_3D, format);
  } catch (...) {
    release();
    throw;
  }
}

SparseImage::~SparseImage() { release(); }

void SparseImage::release() {
  if (view_) vkDestroyImageView(device_, view_, nullptr);
  if (image_) vkDestroyImage(device_, image_, nullptr);
  for (VkDeviceMemory m : chunks_) vkFreeMemory(device_, m, nullptr);  // also unmaps
  mapped_.clear();
  view_ = VK_NULL_HANDLE;
  image_ = VK_NULL_HANDLE;
  chunks_.clear();
  chunk_pages_.clear();
  slot_place_.clear();
}

void SparseImage::submit(const std::vector<VkSparseImageMemoryBind>& binds) const {
  if (binds.empty()) return;
  VkSparseImageMemoryBindInfo image_binds{image_, uint32_t(binds.size()), binds.data()};
  VkBindSparseInfo info{VK_STRUCTURE_TYPE_BIND_SPARSE_INFO};
  info.imageBindCount = 1;
  info.pImageBinds = &image_binds;
  VkFenceCreateInfo fence_info{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  VkFence fence;
  check_vk(vkCreateFence(device_, &fence_info, nullptr, &fence), "vkCreateFence");
  const VkResult r = vkQueueBindSparse(context_.queue(), 1, &info, fence);
  const VkResult w = r == VK_SUCCESS ? vkWaitForFences(device_, 1, &fence, VK_TRUE, UINT64_MAX) : r;
  vkDestroyFence(device_, fence, nullptr);
  check_vk(r, "vkQueueBindSparse");
  check_vk(w, "vkWaitForFences (sparse bind)");
}

VkSparseImageMemoryBind SparseImage::page_region(const Page& p) const {
  VkSparseImageMemoryBind b{};
  b.subresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0};
  b.offset = {int32_t(p.x * page_.width), int32_t(p.y * page_.height), int32_t(p.z * page_.depth)};
  // Edge pages are clipped to the image: the extent must be a page multiple or reach the edge.
  b.extent = {std::min(page_.width, extent_.width - uint32_t(b.offset.x)),
              std::min(page_.height, extent_.height - uint32_t(b.offset.y)),
              std::min(page_.depth, extent_.depth - uint32_t(b.offset.z))};
  return b;
}

void SparseImage::bind(const std::vector<Page>& pages) {
  std::vector<VkSparseImageMemoryBind> binds;
  binds.reserve(pages.size());
  size_t lacking = 0;  // pages of this call without a slot yet
  for (const Page& p : pages) {
    if (p.x >= pages_[0] || p.y >= pages_[1] || p.z >= pages_[2]) throw Error("internal error: page outside the image");
    lacking += slot_[index(p)] < 0;
  }
  for (const Page& p : pages) {
    int32_t& slot = slot_[index(p)];
    if (slot >= 0) continue;
    if (free_slots_.empty()) {
      // As many pages as this bind lacks, but at least 1/16 of the pool so far (at most 64 pages):
      // binds of a page or two at a time (a viewer, --progressive at one brick per batch) would
      // otherwise make one allocation each (drivers allow 4096). The pool then exceeds the most
      // pages ever resident by under 6.25 % or 4 MiB of 64 KiB pages, whichever is smaller.
      const size_t floor_pages = std::min<size_t>(64, slot_place_.size() / 16);
      const uint32_t n = uint32_t(std::min<size_t>(kPagesPerChunk, std::max(lacking, floor_pages)));
      VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
      alloc.allocationSize = page_bytes_ * n;
      alloc.memoryTypeIndex = memory_type_;
      VkDeviceMemory memory;
      check_vk(vkAllocateMemory(device_, &alloc, nullptr, &memory), "vkAllocateMemory (sparse page pool)");
      const uint32_t chunk = uint32_t(chunks_.size());
      const int32_t base = int32_t(slot_place_.size());
      chunks_.push_back(memory);
      chunk_pages_.push_back(n);
      void* ptr = nullptr;
      if (host_coherent_) check_vk(vkMapMemory(device_, memory, 0, VK_WHOLE_SIZE, 0, &ptr), "vkMapMemory (sparse pool)");
      mapped_.push_back(static_cast<uint8_t*>(ptr));
      for (uint32_t i = 0; i < n; ++i) slot_place_.push_back({chunk, i});
      for (int32_t i = int32_t(n) - 1; i >= 0; --i) free_slots_.push_back(base + i);
    }
    slot = free_slots_.back();
    free_slots_.pop_back();
    --lacking;
    VkSparseImageMemoryBind b = page_region(p);
    b.memory = chunks_[slot_place_[size_t(slot)].chunk];
    b.memoryOffset = slot_place_[size_t(slot)].page * page_bytes_;
    binds.push_back(b);
  }
  submit(binds);
  resident_ += binds.size();
}

void SparseImage::unbind(const std::vector<Page>& pages) {
  std::vector<VkSparseImageMemoryBind> binds;
  std::vector<int32_t> freed;
  for (const Page& p : pages) {
    int32_t& slot = slot_[index(p)];
    if (slot < 0) continue;
    VkSparseImageMemoryBind b = page_region(p);  // memory VK_NULL_HANDLE: unbind
    binds.push_back(b);
    freed.push_back(slot);
    slot = -1;
  }
  submit(binds);
  free_slots_.insert(free_slots_.end(), freed.begin(), freed.end());
  resident_ -= binds.size();
}

void SparseImage::write_page(const Page& p, const uint8_t* texels, VkExtent3D extent, size_t texel_bytes) {
  if (p.x >= pages_[0] || p.y >= pages_[1] || p.z >= pages_[2] || extent.width > page_.width ||
      extent.height > page_.height || extent.depth > page_.depth)
    throw Error("internal error: direct write outside the image (page " + std::to_string(p.x) + "," + std::to_string(p.y) +
                "," + std::to_string(p.z) + ")");
  const int32_t slot = slot_[index(p)];
  if (slot < 0 || !host_coherent_) throw Error("internal error: direct write to an unbound or unmapped page");
  if (size_t(slot) >= slot_place_.size() || !mapped_[slot_place_[size_t(slot)].chunk])
    throw Error("internal error: direct write to a page without a mapped slot (slot " + std::to_string(slot) + ")");
  uint8_t* base = mapped_[slot_place_[size_t(slot)].chunk] + slot_place_[size_t(slot)].page * page_bytes_;
#ifdef MADV_POPULATE_WRITE
  // One call maps the page's memory in for writing, instead of a fault per 4 KiB in the copy
  // below (in a VM each fault is a trap: 16 per 64 KiB brick took most of the upload time).
  // Best effort: a kernel without it (< 5.14) returns EINVAL and the copy faults as before.
  {
    const uintptr_t os_page = uintptr_t(::sysconf(_SC_PAGESIZE));
    const uintptr_t begin = uintptr_t(base) / os_page * os_page;
    const uintptr_t end = (uintptr_t(base) + page_bytes_ + os_page - 1) / os_page * os_page;
    ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_POPULATE_WRITE);
  }
#endif
  const size_t row = size_t(extent.width) * texel_bytes, page_row = size_t(page_.width) * texel_bytes;
  for (uint32_t z = 0; z < extent.depth; ++z)
    for (uint32_t y = 0; y < extent.height; ++y)
      std::memcpy(base + (size_t(z) * page_.height + y) * page_row, texels + (size_t(z) * extent.height + y) * row, row);
}

SparseImage::DirectWrites SparseImage::probe_direct_writes(const Context& context, VkFormat format, size_t texel_bytes,
                                                           VkImageUsageFlags usage, VkImageLayout layout) {
  DirectWrites result;
  try {
    // Two pages along x, the second clipped (width page + 5): both layouts must hold.
    VkExtent3D extent{1, 1, 1};
    {
      SparseImage shape(context, format, {256, 64, 64}, usage | VK_IMAGE_USAGE_TRANSFER_SRC_BIT);
      const VkExtent3D page = shape.page_shape();
      extent = {page.width + 5, page.height, page.depth};
    }
    SparseImage image(context, format, extent, usage | VK_IMAGE_USAGE_TRANSFER_SRC_BIT);
    if (!image.host_mappable()) return result;
    const VkExtent3D page = image.page_shape();
    image.bind({{0, 0, 0}, {1, 0, 0}});
    // The layout is set before the host writes, as in the renderer: a transition from UNDEFINED
    // afterwards would be allowed to discard them.
    context.submit_and_wait([&](VkCommandBuffer cmd) {
      VkImageMemoryBarrier barrier{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
      barrier.dstAccessMask = VK_ACCESS_TRANSFER_READ_BIT;
      barrier.oldLayout = VK_IMAGE_LAYOUT_UNDEFINED;
      barrier.newLayout = layout;
      barrier.srcQueueFamilyIndex = barrier.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
      barrier.image = image.handle();
      barrier.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
      vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 0, nullptr, 0,
                           nullptr, 1, &barrier);
    });
    const size_t count = size_t(extent.width) * extent.height * extent.depth;
    std::vector<uint8_t> pattern(count * texel_bytes);
    for (size_t i = 0; i < pattern.size(); ++i) pattern[i] = uint8_t((i * 2654435761u) >> 13);
    for (uint32_t px = 0; px < 2; ++px) {
      const uint32_t x0 = px * page.width, w = std::min(page.width, extent.width - x0);
      std::vector<uint8_t> texels(size_t(w) * page.height * page.depth * texel_bytes);
      for (uint32_t z = 0; z < page.depth; ++z)
        for (uint32_t y = 0; y < page.height; ++y)
          std::memcpy(&texels[(size_t(z) * page.height + y) * w * texel_bytes],
                      &pattern[((size_t(z) * extent.height + y) * extent.width + x0) * texel_bytes], w * texel_bytes);
      image.write_page({px, 0, 0}, texels.data(), {w, page.height, page.depth}, texel_bytes);
    }
    Buffer readback(context, pattern.size(), VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
    auto read_back_matches = [&] {
      std::memset(readback.mapped(), 0, pattern.size());
      context.submit_and_wait([&](VkCommandBuffer cmd) {
        VkMemoryBarrier written{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        written.srcAccessMask = VK_ACCESS_HOST_WRITE_BIT;
        written.dstAccessMask = VK_ACCESS_TRANSFER_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_HOST_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 1, &written, 0,
                             nullptr, 0, nullptr);
        VkBufferImageCopy region{};
        region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
        region.imageExtent = extent;
        vkCmdCopyImageToBuffer(cmd, image.handle(), layout, readback.handle(), 1, &region);
        VkMemoryBarrier host{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
        host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &host, 0, nullptr,
                             0, nullptr);
      });
      return std::memcmp(readback.mapped(), pattern.data(), pattern.size()) == 0;
    };
    result.direct = read_back_matches();
    if (result.direct) {
      image.release_host_pages();
      result.release = read_back_matches();
    }
  } catch (const Error&) {
    result = {};
  }
  return result;
}

void SparseImage::release_host_pages() {
  const uintptr_t page = uintptr_t(::sysconf(_SC_PAGESIZE));
  for (size_t c = 0; c < mapped_.size(); ++c) {
    uint8_t* base = mapped_[c];
    if (!base) continue;
    const uintptr_t begin = (uintptr_t(base) + page - 1) / page * page;
    const uintptr_t end = (uintptr_t(base) + page_bytes_ * chunk_pages_[c]) / page * page;
    if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_DONTNEED);
  }
}

}  // namespace sparsecast::gpu
