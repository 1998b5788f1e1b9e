#include "render/resident_level.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>

#include "gpu/buffer.hpp"
#include "render/gpu_passes.hpp"
#include "shared_types.h"
#include "util/error.hpp"

namespace sparsecast {

VkFormat volume_image_format(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return VK_FORMAT_R8_UNORM;
    case VoxelType::UInt16:
    case VoxelType::Int16: return VK_FORMAT_R16_UNORM;
    case VoxelType::Float32: return VK_FORMAT_R32_SFLOAT;
  }
  return VK_FORMAT_R8_UNORM;
}

VkFormat packed_image_format(VoxelType type, uint32_t components) {
  const bool two = components == 2;
  switch (type) {
    case VoxelType::UInt8: return two ? VK_FORMAT_R8G8_UNORM : VK_FORMAT_R8G8B8A8_UNORM;
    case VoxelType::UInt16:
    case VoxelType::Int16: return two ? VK_FORMAT_R16G16_UNORM : VK_FORMAT_R16G16B16A16_UNORM;
    case VoxelType::Float32: return two ? VK_FORMAT_R32G32_SFLOAT : VK_FORMAT_R32G32B32A32_SFLOAT;
  }
  return VK_FORMAT_R8G8B8A8_UNORM;
}

void prepare_image_texels(VoxelType type, std::vector<uint8_t>& voxels, double value_min, double value_max) {
  if (type == VoxelType::Int16)
    for (size_t b = 0; b + 1 < voxels.size(); b += 2) voxels[b + 1] ^= 0x80;
  if (type == VoxelType::Float32) {
    const float lo = float(value_min), hi = float(value_max);
    for (size_t b = 0; b + 3 < voxels.size(); b += 4) {
      float f;
      std::memcpy(&f, &voxels[b], 4);
      if (!std::isfinite(f)) f = f > 0 ? hi : lo, std::memcpy(&voxels[b], &f, 4);
    }
  }
}

UploadPath UploadPath::probe(gpu::Context& context, VoxelType type, bool allow_direct) {
  UploadPath path;
  const char* copy_only = std::getenv("SPARSECAST_COPY_UPLOAD");
  if (!allow_direct || (copy_only && std::string(copy_only) == "1")) return path;
  const auto probe = gpu::SparseImage::probe_direct_writes(context, volume_image_format(type), voxel_size(type),
                                                           render_detail::kVolumeImageUsage,
                                                           render_detail::kVolumeImageLayout);
  path.direct = probe.direct;
  path.release_host_pages = probe.release;
  return path;
}

ResidentLevel::ResidentLevel(gpu::Context& context, VoxelType type, uint32_t level, const BrickGrid& bricks,
                             const VolumeSplit& split, UploadPath path, uint32_t channels)
    : context_(context), type_(type), level_(level), bricks_(bricks), split_(split), path_(path), channels_(channels) {
  if (!split.possible) throw Error("the level cannot be split into sparse images: " + split.why_not);
  if (split.images > shader::kMaxVolumeImages) throw Error("internal error: too many volume images");
  if (channels == 0 || (channels > 1 && split.slab_depth != 0))
    throw Error("internal error: several channels are stacked in one sparse image");
  const Dims& dims = bricks.dims;
  for (uint32_t k = 0; k < split.images; ++k) {
    // Stacked channels: whole bricks per channel (the shader's clamp keeps every sample within
    // its channel's dims[2] slices, so the padding slices are never read).
    const uint32_t depth = channels > 1 ? channels * stacked_depth() : split.depth(k, dims[2]);
    images_.push_back(std::make_unique<gpu::SparseImage>(context_, volume_image_format(type),
                                                         VkExtent3D{dims[0], dims[1], depth},
                                                         render_detail::kVolumeImageUsage));
    const VkExtent3D page = images_.back()->page_shape();
    if (page.width != bricks.brick[0] || page.height != bricks.brick[1] || page.depth != bricks.brick[2])
      throw Error("the device's sparse page shape " + std::to_string(page.width) + "x" + std::to_string(page.height) +
                  "x" + std::to_string(page.depth) + " differs from the file's brick shape " + format_dims(bricks.brick));
  }
  // Probed on a host-mappable image only: otherwise every write goes through the copy.
  if (!images_[0]->host_mappable()) path_ = {};
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    for (const auto& image : images_) render_detail::prepare_volume_image(cmd, image->handle());
  });
}

// Brick i's own image and page, and for the first brick layer of images 1.. a one-slice copy in
// the last page layer of the image below (the overlap).
std::vector<ResidentLevel::Placement> ResidentLevel::placements(uint32_t i) const {
  if (channels_ > 1) {  // one image, channel c's brick layers from layer c * count[2]
    const auto n = uint32_t(bricks_.brick_count());
    const auto [bx, by, bz] = bricks_.coords(i % n);
    return {{0, {bx, by, i / n * bricks_.count[2] + bz}, 0}};
  }
  const uint32_t layers_per_image = split_.slab_depth ? split_.slab_depth / bricks_.brick[2] : bricks_.count[2];
  const auto [bx, by, bz] = bricks_.coords(i);
  const uint32_t k = std::min(bz / layers_per_image, uint32_t(images_.size()) - 1);
  std::vector<Placement> out{{k, {bx, by, bz - k * layers_per_image}, 0}};
  if (k > 0 && bz == k * layers_per_image) out.push_back({k - 1, {bx, by, layers_per_image}, 1});
  return out;
}

// Brick (bx, by, bz) clipped at the level's edge; bx < count, so bx * brick < dims (no wrap).
VkExtent3D ResidentLevel::extent(uint32_t i) const {
  const BrickGrid& g = bricks_;
  const auto [bx, by, bz] = g.coords(i % g.brick_count());  // a channel's slot: its spatial brick
  return VkExtent3D{std::min(g.brick[0], g.dims[0] - bx * g.brick[0]), std::min(g.brick[1], g.dims[1] - by * g.brick[1]),
                    std::min(g.brick[2], g.dims[2] - bz * g.brick[2])};
}

std::vector<uint32_t> ResidentLevel::change(const std::vector<uint32_t>& bricks, bool bind) {
  if (bricks.empty()) return {};
  vkDeviceWaitIdle(context_.device());  // no frame in flight reads a page that changes
  // Unbinding a page bound to home memory maps nothing (gpu::SparseImage::unbind).
  const bool maps_nothing =
      !bind && std::all_of(images_.begin(), images_.end(), [](const auto& im) { return im->home_memory(); });
  // In prefixes of what the guard allows: it counts two mappings per page until it counts the
  // process's mappings again, which the next round does, so this stops only at the real limit.
  std::vector<uint32_t> rest = bricks;
  while (!rest.empty()) {
    size_t total = 0;
    for (uint32_t i : rest) total += placements(i).size();
    const uint64_t allowed = maps_nothing ? total : context_.sparse_pages_allowed(total);
    if (!bind && allowed < total)
      throw Error("unbinding " + std::to_string(total) + " sparse pages would take lavapipe past vm.max_map_count (" +
                  std::to_string(context_.max_map_count()) + " mappings; sysctl -w vm.max_map_count=262144 raises it)");
    std::vector<std::vector<gpu::SparseImage::Page>> pages(images_.size());
    size_t used = 0, taken = 0;
    for (; taken < rest.size(); ++taken) {  // the list's order is its priority
      const std::vector<Placement> where = placements(rest[taken]);
      if (used + where.size() > allowed) break;
      used += where.size();
      for (const Placement& p : where) pages[p.image].push_back(p.page);
    }
    if (taken == 0) return rest;  // refused
    for (size_t k = 0; k < pages.size(); ++k) bind ? images_[k]->bind(pages[k]) : images_[k]->unbind(pages[k]);
    rest.erase(rest.begin(), rest.begin() + std::ptrdiff_t(taken));
  }
  return {};
}

std::vector<uint32_t> ResidentLevel::bind(const std::vector<uint32_t>& bricks) { return change(bricks, true); }
void ResidentLevel::unbind(const std::vector<uint32_t>& bricks) { change(bricks, false); }

uint64_t ResidentLevel::mappings() const {
  uint64_t n = 0;
  for (const auto& image : images_) n += image->mappings();
  return n;
}

uint64_t ResidentLevel::write(const std::vector<uint32_t>& list, const TexelSource& texels) {
  const size_t texel = voxel_size(type_);
  const size_t brick_bytes = size_t(bricks_.brick[0]) * bricks_.brick[1] * bricks_.brick[2] * texel;
  const size_t per_batch = std::max<size_t>(1, (64u << 20) / brick_bytes);
  uint64_t written = 0;
  std::unique_ptr<gpu::Buffer> staging;  // the copy path only
  if (!path_.direct && !list.empty())
    staging = std::make_unique<gpu::Buffer>(context_, brick_bytes * std::min(per_batch, list.size()),
                                            VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  for (size_t first = 0; first < list.size(); first += per_batch) {
    const size_t n = std::min(per_batch, list.size() - first);
    auto* dst = staging ? static_cast<uint8_t*>(staging->mapped()) : nullptr;
    std::vector<size_t> sizes(n, 0);  // 0: the brick could not be had
    tbb::parallel_for(size_t(0), n, [&](size_t k) {
      std::vector<uint8_t> scratch;
      const std::vector<uint8_t>* voxels = texels(first + k, scratch);
      if (!voxels) return;
      if (voxels->size() > brick_bytes || voxels->empty())
        throw Error("internal error: a brick's texels do not fit its page");
      sizes[k] = voxels->size();
      const uint32_t i = list[first + k];
      if (path_.direct) {
        const VkExtent3D full = extent(i);
        for (const Placement& p : placements(i))
          images_[p.image]->write_page(p.page, voxels->data(), {full.width, full.height, p.slices ? p.slices : full.depth},
                                       texel);
      } else {
        std::memcpy(dst + k * brick_bytes, voxels->data(), voxels->size());
      }
    });
    for (size_t k = 0; k < n; ++k) written += sizes[k];
    if (path_.direct) {
      // Written pages stay in the pool; only our second mapping of them is dropped (see
      // SparseImage::release_host_pages), so RSS counts each resident page once.
      if (path_.release_host_pages)
        for (auto& image : images_) image->release_host_pages();
      continue;
    }
    std::vector<std::vector<VkBufferImageCopy>> regions(images_.size());
    for (size_t k = 0; k < n; ++k) {
      if (!sizes[k]) continue;
      const uint32_t i = list[first + k];
      const VkExtent3D full = extent(i);
      for (const Placement& p : placements(i)) {
        VkBufferImageCopy r{};
        r.bufferOffset = k * brick_bytes;  // a one-slice copy takes the brick's first slice
        r.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
        r.imageOffset = {int32_t(p.page.x * bricks_.brick[0]), int32_t(p.page.y * bricks_.brick[1]),
                         int32_t(p.page.z * bricks_.brick[2])};
        r.imageExtent = {full.width, full.height, p.slices ? p.slices : full.depth};
        regions[p.image].push_back(r);
      }
    }
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      for (size_t img = 0; img < images_.size(); ++img)
        if (!regions[img].empty())
          render_detail::copy_into_volume_image(cmd, staging->handle(), images_[img]->handle(), regions[img]);
    });
  }
  return written;
}

std::vector<uint8_t> ResidentLevel::read_brick(uint32_t brick) const {
  const Placement p = placements(brick)[0];
  const gpu::SparseImage& image = *images_[p.image];
  if (!image.is_bound(p.page)) throw Error("internal error: brick is not resident");
  const VkExtent3D e = extent(brick);
  const size_t bytes = size_t(e.width) * e.height * e.depth * voxel_size(type_);
  gpu::Buffer staging(context_, bytes, VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    render_detail::image_barrier(cmd, image.handle(), render_detail::kVolumeImageLayout,
                                 VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_ACCESS_SHADER_READ_BIT,
                                 VK_ACCESS_TRANSFER_READ_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT,
                                 VK_PIPELINE_STAGE_TRANSFER_BIT);
    VkBufferImageCopy r{};
    r.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    r.imageOffset = {int32_t(p.page.x * bricks_.brick[0]), int32_t(p.page.y * bricks_.brick[1]),
                     int32_t(p.page.z * bricks_.brick[2])};
    r.imageExtent = e;
    vkCmdCopyImageToBuffer(cmd, image.handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, staging.handle(), 1, &r);
    render_detail::image_barrier(cmd, image.handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                                 render_detail::kVolumeImageLayout, VK_ACCESS_TRANSFER_READ_BIT,
                                 VK_ACCESS_SHADER_READ_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT,
                                 VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT);
    VkMemoryBarrier host{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
    host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
    host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
    vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &host, 0, nullptr, 0,
                         nullptr);
  });
  const auto* src = static_cast<const uint8_t*>(staging.mapped());
  return std::vector<uint8_t>(src, src + bytes);
}

uint64_t ResidentLevel::resident_bytes() const {
  uint64_t pages = 0;
  for (const auto& image : images_) pages += image->resident_pages();
  return pages * page_bytes();
}

uint64_t ResidentLevel::pool_bytes() const {
  uint64_t bytes = 0;
  for (const auto& image : images_) bytes += image->pool_bytes();
  return bytes;
}

}  // namespace sparsecast
