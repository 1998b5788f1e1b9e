#pragma once
#include <vulkan/vulkan.h>

#include <atomic>
#include <cstdint>
#include <vector>

#include "gpu/page_slots.hpp"

namespace sparsecast::gpu {
class Context;

// A sparse partially-resident 3D image (one mip level). Its pages (the format's standard sparse
// block shape, e.g. 64x32x32 for R8) are bound from a pool of device memory and unbound back
// into it, in batches: one vkQueueBindSparse with one fence per call (lavapipe binds ~200k pages/s
// batched, ~33k/s with a fence per page; ../shared/docs/lavapipe-sparse.md).
class SparseImage {
 public:
  SparseImage(const Context& context, VkFormat format, VkExtent3D extent, VkImageUsageFlags usage);
  ~SparseImage();
  SparseImage(const SparseImage&) = delete;
  SparseImage& operator=(const SparseImage&) = delete;

  VkImage handle() const { return image_; }
  VkImageView view() const { return view_; }
  VkExtent3D extent() const { return extent_; }
  VkExtent3D page_shape() const { return page_; }
  uint64_t page_bytes() const { return page_bytes_; }
  uint64_t resident_pages() const { return resident_; }
  // Device memory that holds pages: the pool's chunks, or (home_, lavapipe) the resident pages.
  uint64_t pool_bytes() const { return (home_ ? resident_ : uint64_t(slots_.slots())) * page_bytes_; }
  bool home_memory() const { return home_ != VK_NULL_HANDLE; }

  // Pages are named by their page coordinates (origin / page shape).
  struct Page {
    uint32_t x, y, z;
  };
  // Binds memory to pages not yet bound / returns the memory of bound pages to the pool. Pages
  // already in the requested state are left alone.
  void bind(const std::vector<Page>& pages);
  void unbind(const std::vector<Page>& pages);
  bool is_bound(const Page& p) const { return slot_[index(p)] >= 0; }
  // The mappings lavapipe's way of binding makes of this image's address range, by the model in
  // SparseImage::mappings (sparse_image.cpp): runs of neighbouring pages bound to neighbouring
  // offsets of one memory are one mapping, so is each run of never-bound pages. For the stats
  // and tests; the bind guard (Context::sparse_pages_allowed) does not rely on it.
  uint64_t mappings() const;

  // Direct upload: where the page memory is host-visible and coherent (lavapipe), a bound page
  // can be written through the mapping, texels x fastest within the page, at 10+ GB/s instead of
  // vkCmdCopyBufferToImage's ~70 MB/s on lavapipe. The Vulkan spec does not promise that layout,
  // so it is used only after probe_direct_writes() has verified it on this device and format.
  bool host_mappable() const { return host_coherent_; }
  // Writes `extent` texels (x fastest, tightly packed) at the origin of page p, which must be bound.
  void write_page(const Page& p, const uint8_t* texels, VkExtent3D extent, size_t texel_bytes);
  // Drops this process's page-table entries for the mapped pool (madvise MADV_DONTNEED) without
  // freeing the memory: on lavapipe the pool is shared memory mapped twice (our mapping and the
  // image's), and RSS counts every page touched through either. Only where the probe showed
  // that the texels survive it.
  void release_host_pages();

  // Creates a small sparse image of `format`, writes a pattern into a full and a clipped page
  // through the mapping, reads it back with a copy and compares (`direct`: every texel matches);
  // then releases the host pages and compares again (`release`).
  struct DirectWrites {
    bool direct = false, release = false;
  };
  // `usage` and `layout`: the renderer's own for its volume images (copying out of `layout` must
  // be allowed: GENERAL or TRANSFER_SRC_OPTIMAL), since usage can change a driver's tiling.
  static DirectWrites probe_direct_writes(const Context& context, VkFormat format, size_t texel_bytes,
                                          VkImageUsageFlags usage, VkImageLayout layout);

 private:
  size_t index(const Page& p) const { return (size_t(p.z) * pages_[1] + p.y) * pages_[0] + p.x; }
  void submit(const std::vector<VkSparseImageMemoryBind>& binds) const;
  VkSparseImageMemoryBind page_region(const Page& p) const;  // the page's texels, no memory yet
  void release();

  const Context& context_;
  VkDevice device_;
  VkImage image_ = VK_NULL_HANDLE;
  VkImageView view_ = VK_NULL_HANDLE;
  VkExtent3D extent_{}, page_{};
  uint32_t pages_[3] = {0, 0, 0};
  uint64_t page_bytes_ = 0;
  uint32_t memory_type_ = 0;
  uint64_t resident_ = 0;
  // Pool: chunks of at most kPagesPerChunk pages, each sized to the pages a bind still lacks (at
  // least 1/16 of the pool, at most 64 pages, so that small binds do not make an allocation each):
  // the pool stays within the most pages ever resident plus min(6.25 %, 64 pages), so a budget
  // that counts resident pages counts the pool. Slots are PageSlots' (one block per chunk), given
  // to neighbouring pages in runs (see bind).
  static constexpr uint32_t kPagesPerChunk = 256;
  void grow_pool(size_t lacking);
  PageSlots slots_;
  std::vector<VkDeviceMemory> chunks_;
  std::vector<uint32_t> chunk_pages_;
  std::vector<uint8_t*> mapped_;  // per chunk, when host_coherent_
  bool host_coherent_ = false;
  // Per page: its slot (home_: 0); kNeverBound; or kReleased (home_ only: unbound after being
  // bound, still mapped to its home memory, which is freed).
  static constexpr int32_t kNeverBound = -1, kReleased = -2;
  std::vector<int32_t> slot_;
  // Lavapipe only (where try_home's check passes): instead of a pool, one allocation as large as
  // the image's pages, page i bound at offset i x page bytes. Lavapipe's device memory is a range
  // of one memfd, allocated on first touch, so only written pages take memory; a page unbound is
  // left mapped and its memory freed (madvise MADV_REMOVE through our mapping, which punches a
  // hole in the file: it reads as zeros, as an unbound page does). Every page once bound then sits
  // in one mapping with its once-bound neighbours (addresses and file offsets run on together),
  // in whatever order the pages came: a resident set of r runs takes at most 2r + 1 mappings,
  // where a pool takes up to two per page, and evictions leave none behind (lavapipe maps an
  // unbound page anew, anonymous and shared: one mapping per page that never merges).
  void try_home();
  VkDeviceMemory home_ = VK_NULL_HANDLE;
  uint8_t* home_map_ = nullptr;
  // home_: the pages written since release_host_pages (write_page runs on several threads).
  std::atomic<size_t> written_lo_{SIZE_MAX}, written_hi_{0};
};

}  // namespace sparsecast::gpu
