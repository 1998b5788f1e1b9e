// VolumeRenderer's residency half (a stage file of one class, as pbrt-v4 splits its integrators):
// binding, uploading and unbinding bricks of the level drawn and of its stand-in, and reading
// resident pages back. The GPU passes are in volume_renderer.cpp.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cstring>

#include "util/error.hpp"
#include "gpu/buffer.hpp"
#include "render/gpu_passes.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast {

using render_detail::copy_into_volume_image;
using render_detail::prepare_texels;

// Reads, checks and uploads the bricks of one level (the fine level or the coarse stand-in: the
// same path for every level, so a corrupt brick behaves the same at any level). Pages must be
// bound already. Bricks are read and decompressed in parallel (TBB) and written through the
// mapping (direct) or through one staging buffer, ~64 MiB at a time. A brick that cannot be read
// is left out and returned in `failed`, not fatal: the caller unbinds it and treats it as missing.
VolumeRenderer::BrickUpload VolumeRenderer::upload_bricks(uint32_t level, const BrickGrid& g,
                                                          const std::vector<uint32_t>& list,
                                                          const std::function<std::vector<Placement>(uint32_t)>& placements,
                                                          const std::vector<gpu::SparseImage*>& images,
                                                          const DecodedBricks* decoded) {
  BrickUpload result;
  const size_t texel = voxel_size(info_.type);
  const size_t brick_bytes = size_t(g.brick[0]) * g.brick[1] * g.brick[2] * texel;
  const size_t per_batch = std::max<size_t>(1, (64u << 20) / brick_bytes);
  // Brick (bx, by, bz) clipped at the level's edge; bx < count, so bx * brick < dims (no wrap).
  auto extent_of = [&](uint32_t i) {
    const auto [bx, by, bz] = g.coords(i);
    return VkExtent3D{std::min(g.brick[0], g.dims[0] - bx * g.brick[0]), std::min(g.brick[1], g.dims[1] - by * g.brick[1]),
                      std::min(g.brick[2], g.dims[2] - bz * g.brick[2])};
  };
  std::unique_ptr<gpu::Buffer> staging;  // the copy path only
  if (!direct_upload_ && !list.empty())
    staging = std::make_unique<gpu::Buffer>(context_, brick_bytes * std::min(per_batch, list.size()),
                                            VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  for (size_t first = 0; first < list.size(); first += per_batch) {
    const size_t n = std::min(per_batch, list.size() - first);
    auto* dst = staging ? static_cast<uint8_t*>(staging->mapped()) : nullptr;
    std::vector<size_t> sizes(n);
    std::vector<std::string> errors(n);
    tbb::parallel_for(size_t(0), n, [&](size_t k) {
      const uint32_t i = list[first + k];
      std::vector<uint8_t> read;
      const std::vector<uint8_t>* texels = &read;
      const auto ahead = decoded ? decoded->find(brick_key(level, i)) : DecodedBricks::const_iterator{};
      if (decoded && ahead != decoded->end()) {
        if (!ahead->second.error.empty()) {
          errors[k] = ahead->second.error;
          return;
        }
        texels = &ahead->second.texels;
      } else {
        if (decoded) ++synchronous_reads_;  // a stream's pump should never get here
        DecodedBrick b = decode_brick(*reader_, level, i);
        if (!b.error.empty()) {
          errors[k] = b.error;
          return;
        }
        read = std::move(b.texels);
      }
      const std::vector<uint8_t>& voxels = *texels;
      sizes[k] = voxels.size();
      if (direct_upload_) {
        const VkExtent3D full = extent_of(i);
        for (const Placement& p : placements(i))
          images[p.image]->write_page(p.page, voxels.data(), {full.width, full.height, p.slices ? p.slices : full.depth},
                                      texel);
      } else {
        std::memcpy(dst + k * brick_bytes, voxels.data(), voxels.size());
      }
    });
    for (size_t k = 0; k < n; ++k) {
      if (errors[k].empty()) {
        result.bytes_uploaded += sizes[k];
      } else {
        result.failed.push_back(list[first + k]);
        if (result.first_error.empty()) result.first_error = errors[k];
      }
    }
    if (direct_upload_) {
      // Written pages stay in the pool; only our second mapping of them is dropped (see
      // SparseImage::release_host_pages), so RSS counts each resident page once.
      if (release_host_pages_)
        for (gpu::SparseImage* image : images) image->release_host_pages();
      continue;
    }
    std::vector<std::vector<VkBufferImageCopy>> regions(images.size());
    for (size_t k = 0; k < n; ++k) {
      if (!errors[k].empty()) continue;
      const VkExtent3D full = extent_of(list[first + k]);
      for (const Placement& p : placements(list[first + k])) {
        VkBufferImageCopy r{};
        r.bufferOffset = k * brick_bytes;  // a one-slice copy takes the brick's first slice
        r.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
        r.imageOffset = {int32_t(p.page.x * g.brick[0]), int32_t(p.page.y * g.brick[1]), int32_t(p.page.z * g.brick[2])};
        r.imageExtent = {full.width, full.height, p.slices ? p.slices : full.depth};
        regions[p.image].push_back(r);
      }
    }
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      for (size_t img = 0; img < images.size(); ++img)
        if (!regions[img].empty()) copy_into_volume_image(cmd, staging->handle(), images[img]->handle(), regions[img]);
    });
  }
  return result;
}

// Binds and uploads bricks of the coarse stand-in (one image, no split); bricks that cannot be
// read are unbound again and no longer resident (their blocks are not drawn).
VolumeRenderer::DecodedBrick VolumeRenderer::decode_brick(const ScvReader& reader, uint32_t level, uint32_t brick) {
  DecodedBrick out;
  const BrickGrid g = make_brick_grid(reader.levels().at(level).dims, reader.header().brick);
  const auto [bx, by, bz] = g.coords(brick);
  try {
    out.texels = reader.read_brick(level, bx, by, bz);
  } catch (const Error& e) {
    out.error = e.what();
    return out;
  }
  prepare_texels(reader.header().type, out.texels, reader.header().value_min, reader.header().value_max);
  return out;
}

VolumeRenderer::BrickUpload VolumeRenderer::upload_coarse_bricks(const std::vector<uint32_t>& list,
                                                                 const DecodedBricks* decoded) {
  auto placements = [&](uint32_t i) {
    const auto [x, y, z] = coarse_.bricks.coords(i);
    return std::vector<Placement>{{0, {x, y, z}, 0}};
  };
  std::vector<gpu::SparseImage::Page> pages;
  for (uint32_t i : list) pages.push_back(placements(i)[0].page);
  coarse_image_->bind(pages);
  BrickUpload result = upload_bricks(coarse_.level, coarse_.bricks, list, placements, {coarse_image_.get()}, decoded);
  pages.clear();
  for (uint32_t i : result.failed) {
    coarse_.resident[i] = 0;
    pages.push_back(placements(i)[0].page);
  }
  coarse_image_->unbind(pages);
  return result;
}

// Where brick i of the level drawn lives: its own image and page, and for the first brick layer
// of images 1.. a one-slice copy in the last page layer of the image below (the overlap).
std::vector<VolumeRenderer::Placement> VolumeRenderer::fine_placements(uint32_t i) const {
  const uint32_t layers_per_image = split_.slab_depth ? split_.slab_depth / fine_.bricks.brick[2] : fine_.bricks.count[2];
  const auto [bx, by, bz] = fine_.bricks.coords(i);
  const uint32_t k = std::min(bz / layers_per_image, uint32_t(sparse_images_.size()) - 1);
  std::vector<Placement> out{{k, {bx, by, bz - k * layers_per_image}, 0}};
  if (k > 0 && bz == k * layers_per_image) out.push_back({k - 1, {bx, by, layers_per_image}, 1});
  return out;
}

ResidencyStats VolumeRenderer::update_stand_in(const std::vector<uint8_t>& resident, const DecodedBricks* decoded) {
  if (!coarse_image_) throw Error("internal error: update_stand_in without a stand-in");
  if (resident.size() != coarse_.bricks.brick_count()) throw Error("internal error: stand-in mask has the wrong size");
  vkDeviceWaitIdle(context_.device());
  ResidencyStats stats;
  const auto t0 = std::chrono::steady_clock::now();
  const ResidencyChange change = residency_change(coarse_.resident, resident);
  std::vector<gpu::SparseImage::Page> pages;
  for (uint32_t i : change.unbind) {
    const auto [x, y, z] = coarse_.bricks.coords(i);
    pages.push_back({x, y, z});
  }
  coarse_image_->unbind(pages);
  for (uint32_t i : change.bind) coarse_.resident[i] = 1;
  for (uint32_t i : change.unbind) coarse_.resident[i] = 0;
  const BrickUpload uploaded = upload_coarse_bricks(change.bind, decoded);  // binds; unbinds what fails
  stats.bricks_bound = change.bind.size() - uploaded.failed.size();
  stats.bricks_unbound = change.unbind.size();
  stats.bricks_failed = stats.coarse_bricks_failed = uploaded.failed.size();
  stats.bytes_uploaded = uploaded.bytes_uploaded;
  stats.first_error = uploaded.first_error;
  stats.direct = direct_upload_;
  stats.upload_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  apply_multires_ranges();
  return stats;
}

std::vector<uint8_t> VolumeRenderer::read_resident_brick(bool stand_in, uint32_t brick) const {
  const LevelResidency& lv = stand_in ? coarse_ : fine_;
  if (brick >= lv.resident.size() || !lv.resident[brick]) throw Error("internal error: brick is not resident");
  const Placement p = stand_in ? Placement{0, {0, 0, 0}, 0} : fine_placements(brick)[0];
  const gpu::SparseImage& image = stand_in ? *coarse_image_ : *sparse_images_[p.image];
  const auto [bx, by, bz] = lv.bricks.coords(brick);
  const gpu::SparseImage::Page page = stand_in ? gpu::SparseImage::Page{bx, by, bz} : p.page;
  const VkExtent3D extent{std::min(lv.bricks.brick[0], lv.bricks.dims[0] - bx * lv.bricks.brick[0]),
                          std::min(lv.bricks.brick[1], lv.bricks.dims[1] - by * lv.bricks.brick[1]),
                          std::min(lv.bricks.brick[2], lv.bricks.dims[2] - bz * lv.bricks.brick[2])};
  const size_t texel = voxel_size(info_.type);
  const size_t bytes = size_t(extent.width) * extent.height * extent.depth * texel;
  gpu::Buffer staging(context_, bytes, VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    render_detail::image_barrier(cmd, image.handle(), render_detail::kVolumeImageLayout,
                                 VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_ACCESS_SHADER_READ_BIT,
                                 VK_ACCESS_TRANSFER_READ_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT,
                                 VK_PIPELINE_STAGE_TRANSFER_BIT);
    VkBufferImageCopy r{};
    r.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    r.imageOffset = {int32_t(page.x * lv.bricks.brick[0]), int32_t(page.y * lv.bricks.brick[1]),
                     int32_t(page.z * lv.bricks.brick[2])};
    r.imageExtent = extent;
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

ResidencyStats VolumeRenderer::update_residency(const std::vector<uint8_t>& resident, const DecodedBricks* decoded) {
  if (!sparse()) throw Error("update_residency needs a sparse volume");
  if (resident.size() != fine_.bricks.brick_count()) throw Error("internal error: residency mask has the wrong size");
  vkDeviceWaitIdle(context_.device());
  ResidencyStats stats;
  const ResidencyChange change = residency_change(fine_.resident, resident);
  auto placements = [&](uint32_t i) { return fine_placements(i); };
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::vector<gpu::SparseImage::Page>> pages(sparse_images_.size());
  for (uint32_t i : change.unbind)
    for (const Placement& p : placements(i)) pages[p.image].push_back(p.page);
  for (size_t k = 0; k < pages.size(); ++k) sparse_images_[k]->unbind(pages[k]), pages[k].clear();
  for (uint32_t i : change.bind)
    for (const Placement& p : placements(i)) pages[p.image].push_back(p.page);
  for (size_t k = 0; k < pages.size(); ++k) sparse_images_[k]->bind(pages[k]);
  const auto t1 = std::chrono::steady_clock::now();
  stats.bricks_bound = change.bind.size();
  stats.bricks_unbound = change.unbind.size();
  std::vector<gpu::SparseImage*> images;
  for (auto& image : sparse_images_) images.push_back(image.get());
  const BrickUpload uploaded = upload_bricks(fine_.level, fine_.bricks, change.bind, placements, images, decoded);
  const std::vector<uint32_t>& failed = uploaded.failed;
  stats.bytes_uploaded = uploaded.bytes_uploaded;
  stats.first_error = uploaded.first_error;
  stats.direct = direct_upload_;
  const auto t2 = std::chrono::steady_clock::now();
  stats.bind_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  stats.upload_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
  fine_.resident = resident;
  // Bricks that could not be read (corrupt, truncated): unbound again and treated as missing, so
  // their blocks are skipped and the frame renders without them.
  if (!failed.empty()) {
    std::vector<std::vector<gpu::SparseImage::Page>> drop(sparse_images_.size());
    for (uint32_t i : failed) {
      fine_.resident[i] = 0;
      for (const Placement& p : placements(i)) drop[p.image].push_back(p.page);
    }
    for (size_t k = 0; k < drop.size(); ++k) sparse_images_[k]->unbind(drop[k]);
    stats.bricks_failed = failed.size();
    stats.bricks_bound -= failed.size();
  }
  if (coarse_image_) {  // the coarse stand-in stays; blocks switch between the two levels
    apply_multires_ranges();
    return stats;
  }
  block_ranges_ = sparse_block_ranges(fine_, grid_, sparse_apron_);
  count_uncovered();
  if (maps_->ready()) {  // maps exist: refresh the block ranges they are built from
    maps_->update_ranges(std::move(block_ranges_));
    block_ranges_ = {};
  }
  return stats;
}

}  // namespace sparsecast
