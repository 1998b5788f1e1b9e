#include "gpu/sparse_image.hpp"

#include <algorithm>
#include <string>

#include "core/error.hpp"
#include "gpu/context.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {

SparseImage::SparseImage(const Context& context, VkFormat format, VkExtent3D extent, VkImageUsageFlags usage)
    : context_(context), device_(context.device()), extent_(extent) {
  if (!context.has_sparse())
    throw Error("the Vulkan device has no sparse residency for 3D images (lavapipe needs Mesa >= 24.2)");
  const VkImageCreateFlags flags = VK_IMAGE_CREATE_SPARSE_BINDING_BIT | VK_IMAGE_CREATE_SPARSE_RESIDENCY_BIT;
  VkImageFormatProperties format_props;
  if (vkGetPhysicalDeviceImageFormatProperties(context.physical_device(), format, VK_IMAGE_TYPE_3D,
                                               VK_IMAGE_TILING_OPTIMAL, usage, flags, &format_props) != VK_SUCCESS)
    throw Error("the Vulkan device has no sparse 3D images of this format");
  if (extent.width > format_props.maxExtent.width || extent.height > format_props.maxExtent.height ||
      extent.depth > format_props.maxExtent.depth)
    throw Error("sparse image of " + std::to_string(extent.width) + "x" + std::to_string(extent.height) + "x" +
                std::to_string(extent.depth) + " exceeds the device limit");
  VkImageCreateInfo info{VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
  info.flags = flags;
  info.imageType = VK_IMAGE_TYPE_3D;
  info.format = format;
  info.extent = extent;
  info.mipLevels = 1;
  info.arrayLayers = 1;
  info.samples = VK_SAMPLE_COUNT_1_BIT;
  info.tiling = VK_IMAGE_TILING_OPTIMAL;
  info.usage = usage;
  info.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  info.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
  check_vk(vkCreateImage(device_, &info, nullptr, &image_), "vkCreateImage (sparse)");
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
    pages_[0] = (extent.width + page_.width - 1) / page_.width;
    pages_[1] = (extent.height + page_.height - 1) / page_.height;
    pages_[2] = (extent.depth + page_.depth - 1) / page_.depth;
    slot_.assign(size_t(pages_[0]) * pages_[1] * pages_[2], -1);
    VkImageViewCreateInfo view_info{VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO};
    view_info.image = image_;
    view_info.viewType = VK_IMAGE_VIEW_TYPE_3D;
    view_info.format = format;
    view_info.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
    check_vk(vkCreateImageView(device_, &view_info, nullptr, &view_), "vkCreateImageView (sparse)");
  } catch (...) {
    release();
    throw;
  }
}

SparseImage::~SparseImage() { release(); }

void SparseImage::release() {
  if (view_) vkDestroyImageView(device_, view_, nullptr);
  if (image_) vkDestroyImage(device_, image_, nullptr);
  for (VkDeviceMemory m : chunks_) vkFreeMemory(device_, m, nullptr);
  view_ = VK_NULL_HANDLE;
  image_ = VK_NULL_HANDLE;
  chunks_.clear();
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

void SparseImage::bind(const std::vector<Page>& pages) {
  std::vector<VkSparseImageMemoryBind> binds;
  binds.reserve(pages.size());
  for (const Page& p : pages) {
    if (p.x >= pages_[0] || p.y >= pages_[1] || p.z >= pages_[2]) throw Error("internal error: page outside the image");
    int32_t& slot = slot_[index(p)];
    if (slot >= 0) continue;
    if (free_slots_.empty()) {
      VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
      alloc.allocationSize = page_bytes_ * kPagesPerChunk;
      alloc.memoryTypeIndex = memory_type_;
      VkDeviceMemory memory;
      check_vk(vkAllocateMemory(device_, &alloc, nullptr, &memory), "vkAllocateMemory (sparse page pool)");
      const int32_t base = int32_t(chunks_.size() * kPagesPerChunk);
      chunks_.push_back(memory);
      for (int32_t i = int32_t(kPagesPerChunk) - 1; i >= 0; --i) free_slots_.push_back(base + i);
    }
    slot = free_slots_.back();
    free_slots_.pop_back();
    VkSparseImageMemoryBind b{};
    b.subresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0};
    b.offset = {int32_t(p.x * page_.width), int32_t(p.y * page_.height), int32_t(p.z * page_.depth)};
    // Edge pages are clipped to the image: the extent must be a page multiple or reach the edge.
    b.extent = {std::min(page_.width, extent_.width - uint32_t(b.offset.x)),
                std::min(page_.height, extent_.height - uint32_t(b.offset.y)),
                std::min(page_.depth, extent_.depth - uint32_t(b.offset.z))};
    b.memory = chunks_[size_t(slot) / kPagesPerChunk];
    b.memoryOffset = (size_t(slot) % kPagesPerChunk) * page_bytes_;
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
    VkSparseImageMemoryBind b{};
    b.subresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0};
    b.offset = {int32_t(p.x * page_.width), int32_t(p.y * page_.height), int32_t(p.z * page_.depth)};
    b.extent = {std::min(page_.width, extent_.width - uint32_t(b.offset.x)),
                std::min(page_.height, extent_.height - uint32_t(b.offset.y)),
                std::min(page_.depth, extent_.depth - uint32_t(b.offset.z))};
    b.memory = VK_NULL_HANDLE;
    binds.push_back(b);
    freed.push_back(slot);
    slot = -1;
  }
  submit(binds);
  free_slots_.insert(free_slots_.end(), freed.begin(), freed.end());
  resident_ -= binds.size();
}

}  // namespace sparsecast::gpu
