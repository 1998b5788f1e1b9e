#include "gpu/sparse_image.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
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
    slot_.assign(size_t(pages_[0]) * pages_[1] * pages_[2], kNeverBound);
    if (context.is_lavapipe() && host_coherent_) try_home();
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
  if (home_) vkFreeMemory(device_, home_, nullptr);  // also unmaps
  home_ = VK_NULL_HANDLE;
  home_map_ = nullptr;
  mapped_.clear();
  view_ = VK_NULL_HANDLE;
  image_ = VK_NULL_HANDLE;
  chunks_.clear();
  chunk_pages_.clear();
  slots_ = PageSlots();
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

void SparseImage::grow_pool(size_t lacking) {
  while (slots_.free_slots() < lacking) {
    // As many pages as this bind lacks, but at least 1/16 of the pool so far (at most 64 pages):
    // binds of a page or two at a time (a viewer, --progressive at one brick per batch) would
    // otherwise make one allocation each (drivers allow 4096). The pool then exceeds the most
    // pages ever resident by under 6.25 % or 4 MiB of 64 KiB pages, whichever is smaller.
    const size_t floor_pages = std::min<size_t>(64, slots_.slots() / 16);
    const uint32_t n =
        uint32_t(std::min<size_t>(kPagesPerChunk, std::max(lacking - slots_.free_slots(), floor_pages)));
    VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    alloc.allocationSize = page_bytes_ * n;
    alloc.memoryTypeIndex = memory_type_;
    VkDeviceMemory memory;
    check_vk(vkAllocateMemory(device_, &alloc, nullptr, &memory), "vkAllocateMemory (sparse page pool)");
    chunks_.push_back(memory);
    chunk_pages_.push_back(n);
    void* ptr = nullptr;
    if (host_coherent_) check_vk(vkMapMemory(device_, memory, 0, VK_WHOLE_SIZE, 0, &ptr), "vkMapMemory (sparse pool)");
    mapped_.push_back(static_cast<uint8_t*>(ptr));
    slots_.add_block(n);
  }
}

void SparseImage::bind(const std::vector<Page>& pages) {
  std::vector<size_t> lacking;  // page indices without a slot, in address order
  lacking.reserve(pages.size());
  for (const Page& p : pages) {
    if (p.x >= pages_[0] || p.y >= pages_[1] || p.z >= pages_[2]) throw Error("internal error: page outside the image");
    if (slot_[index(p)] < 0) lacking.push_back(index(p));
  }
  std::sort(lacking.begin(), lacking.end());
  lacking.erase(std::unique(lacking.begin(), lacking.end()), lacking.end());
  if (home_) {
    std::vector<VkSparseImageMemoryBind> binds;
    for (size_t i : lacking) {
      if (slot_[i] == kNeverBound) {  // a released page is still bound to its home memory
        const Page p{uint32_t(i % pages_[0]), uint32_t(i / pages_[0] % pages_[1]), uint32_t(i / pages_[0] / pages_[1])};
        VkSparseImageMemoryBind bind = page_region(p);
        bind.memory = home_;
        bind.memoryOffset = uint64_t(i) * page_bytes_;
        binds.push_back(bind);
      }
      slot_[i] = 0;
    }
    submit(binds);
    resident_ += lacking.size();
    return;
  }
  grow_pool(lacking.size());
  // Lavapipe places page (x, y, z) at (x + (y + z * rows) * columns) x 64 KiB of the image's
  // reservation (llvmpipe_get_texel_offset), the order of index(), and mmaps each bound page on
  // its own at its slot's offset of the memory's file: neighbouring indices bound to
  // neighbouring slots of one chunk are one mapping after the kernel merges them. So each run
  // of neighbouring indices takes neighbouring slots, continuing a bound neighbour's where free.
  std::vector<VkSparseImageMemoryBind> binds;
  binds.reserve(lacking.size());
  std::vector<int32_t> taken;
  const size_t total = slot_.size();
  for (size_t a = 0; a < lacking.size();) {
    size_t b = a + 1;
    while (b < lacking.size() && lacking[b] == lacking[b - 1] + 1) ++b;
    const size_t first = lacking[a], end = lacking[b - 1] + 1;
    const int32_t before = first > 0 && slot_[first - 1] >= 0 ? slot_[first - 1] : -1;
    const int32_t after = end < total && slot_[end] >= 0 ? slot_[end] : -1;
    taken.clear();
    slots_.take_run(uint32_t(b - a), before, after, taken);
    for (size_t k = 0; k < taken.size(); ++k) {
      const size_t i = first + k;
      slot_[i] = taken[k];
      const Page p{uint32_t(i % pages_[0]), uint32_t(i / pages_[0] % pages_[1]), uint32_t(i / pages_[0] / pages_[1])};
      VkSparseImageMemoryBind bind = page_region(p);
      bind.memory = chunks_[slots_.block_of(taken[k])];
      bind.memoryOffset = uint64_t(slots_.offset_in_block(taken[k])) * page_bytes_;
      binds.push_back(bind);
    }
    a = b;
  }
  submit(binds);
  resident_ += binds.size();
}

void SparseImage::unbind(const std::vector<Page>& pages) {
  std::vector<VkSparseImageMemoryBind> binds;
  std::vector<int32_t> freed;
  uint64_t released = 0;
  for (const Page& p : pages) {
    int32_t& slot = slot_[index(p)];
    if (slot < 0) continue;
    if (home_) {
      // Frees the page's memory; the image keeps its mapping (page_bytes_ is a multiple of the
      // OS page: try_home checks). The caller waits for the device first (ResidentLevel).
      uint8_t* base = home_map_ + uint64_t(index(p)) * page_bytes_;
      if (::madvise(base, page_bytes_, MADV_REMOVE) != 0)
        throw Error("madvise(MADV_REMOVE) failed on a sparse page's memory: " + std::string(std::strerror(errno)));
      slot = kReleased;
      ++released;
      continue;
    }
    binds.push_back(page_region(p));  // memory VK_NULL_HANDLE: unbind
    freed.push_back(slot);
    slot = kNeverBound;
  }
  submit(binds);
  for (int32_t s : freed) slots_.release(s);
  resident_ -= binds.size() + released;
}

uint64_t SparseImage::mappings() const {
  // Two neighbouring pages share a mapping where both were never bound (the reservation), both
  // were once bound to home memory (offsets = indices), or both are bound to neighbouring slots
  // of one chunk: the kernel merges mappings of one file whose addresses and offsets both run on
  // (a page's mmap is merged with either neighbour then). A pool's unbound page is mapped anew
  // by lavapipe, anonymous: on its own (slot kNeverBound here, so this undercounts those).
  uint64_t n = slot_.empty() ? 0 : 1;
  for (size_t i = 1; i < slot_.size(); ++i) {
    const int32_t a = slot_[i - 1], b = slot_[i];
    const bool joined = (a == kNeverBound && b == kNeverBound) || (home_ && a != kNeverBound && b != kNeverBound) ||
                        (!home_ && a >= 0 && slots_.adjacent(a, b));
    n += !joined;
  }
  return n;
}

void SparseImage::try_home() {
  const uint64_t bytes = page_bytes_ * slot_.size();
  const uint64_t os_page = uint64_t(::sysconf(_SC_PAGESIZE));
  if (page_bytes_ % os_page != 0) return;
  VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  alloc.allocationSize = bytes;
  alloc.memoryTypeIndex = memory_type_;
  VkDeviceMemory memory;
  if (vkAllocateMemory(device_, &alloc, nullptr, &memory) != VK_SUCCESS) return;  // a pool, then
  void* ptr = nullptr;
  if (vkMapMemory(device_, memory, 0, VK_WHOLE_SIZE, 0, &ptr) != VK_SUCCESS || !ptr) {
    vkFreeMemory(device_, memory, nullptr);
    return;
  }
  // The memory must be file-backed shared memory that MADV_REMOVE frees and that reads as zeros
  // after it (else unbinding would keep the memory): a page's first byte written, removed, read.
  uint8_t* map = static_cast<uint8_t*>(ptr);
  map[0] = 0x5a;
  if (::madvise(map, os_page, MADV_REMOVE) != 0 || map[0] != 0) {
    vkFreeMemory(device_, memory, nullptr);
    return;
  }
  home_ = memory;
  home_map_ = map;
}

void SparseImage::write_page(const Page& p, const uint8_t* texels, VkExtent3D extent, size_t texel_bytes) {
  if (p.x >= pages_[0] || p.y >= pages_[1] || p.z >= pages_[2] || extent.width > page_.width ||
      extent.height > page_.height || extent.depth > page_.depth)
    throw Error("internal error: direct write outside the image (page " + std::to_string(p.x) + "," + std::to_string(p.y) +
                "," + std::to_string(p.z) + ")");
  const int32_t slot = slot_[index(p)];
  if (slot < 0 || !host_coherent_) throw Error("internal error: direct write to an unbound or unmapped page");
  if (!home_ && (size_t(slot) >= slots_.slots() || !mapped_[slots_.block_of(slot)]))
    throw Error("internal error: direct write to a page without a mapped slot (slot " + std::to_string(slot) + ")");
  if (home_) {
    const size_t i = index(p);
    for (size_t lo = written_lo_.load(); i < lo && !written_lo_.compare_exchange_weak(lo, i);) {}
    for (size_t hi = written_hi_.load(); i + 1 > hi && !written_hi_.compare_exchange_weak(hi, i + 1);) {}
  }
  uint8_t* base = home_ ? home_map_ + uint64_t(index(p)) * page_bytes_
                        : mapped_[slots_.block_of(slot)] + uint64_t(slots_.offset_in_block(slot)) * page_bytes_;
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
  if (home_) {  // the pages written since the last call: page-aligned, a page multiple (try_home)
    const size_t lo = written_lo_.exchange(SIZE_MAX), hi = written_hi_.exchange(0);
    if (lo < hi) ::madvise(home_map_ + lo * page_bytes_, (hi - lo) * page_bytes_, MADV_DONTNEED);
    return;
  }
  for (size_t c = 0; c < mapped_.size(); ++c) {
    uint8_t* base = mapped_[c];
    if (!base) continue;
    const uintptr_t begin = (uintptr_t(base) + page - 1) / page * page;
    const uintptr_t end = (uintptr_t(base) + page_bytes_ * chunk_pages_[c]) / page * page;
    if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_DONTNEED);
  }
}

}  // namespace sparsecast::gpu
