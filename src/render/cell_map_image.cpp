#include "render/cell_map_image.hpp"

#include <bit>
#include <chrono>
#include <cstring>

#include "core/error.hpp"
#include "render/gpu_passes.hpp"

namespace sparsecast {

using namespace render_detail;

namespace {
constexpr VkImageUsageFlags kUsage = VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT;
}

CellMapImage::CellMapImage(gpu::Context& context) : context_(context) {
  stand_in_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R32G32B32A32_UINT, VkExtent3D{1, 1, 1},
                                           kUsage);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    stand_in_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
}

void CellMapImage::reset(const DenseVolume& volume, const ValueMapping& mapping, const Dims& map) {
  clear();
  if (!cell_map_supported(volume.info.type) || volume.info.byte_size() > kMaxVolumeBytes) return;
  volume_ = volume;
  mapping_ = mapping;
  map_ = map;
}

void CellMapImage::clear() {
  volume_ = {};
  occupancy_ = {};
  masks_ = {};
  map_ = {};
  image_.reset();
  staging_.reset();
  stale_ = true;
}

void CellMapImage::set_table(std::vector<uint32_t> prefix) {
  prefix_ = std::move(prefix);
  stale_ = true;
}

CellMapTimes CellMapImage::build() {
  if (!available() || prefix_.empty()) throw Error("internal error: cell map built without a volume or a table");
  using Clock = std::chrono::steady_clock;
  const auto ms = [](Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); };
  const auto t0 = Clock::now();
  cell_occupancy(volume_, mapping_, prefix_, occupancy_);
  const auto t1 = Clock::now();
  block_cell_masks(occupancy_, volume_.info.dims, map_, masks_);
  uint64_t visible = 0, cells = 0;
  for (size_t b = 0; b < masks_.size(); b += 4) {
    const int n = std::popcount(masks_[b]) + std::popcount(masks_[b + 1]) + std::popcount(masks_[b + 2]) +
                  std::popcount(masks_[b + 3]);
    visible += n;
    cells += n ? 125 : 0;
  }
  visible_fraction_ = cells ? double(visible) / double(cells) : 0.0;
  const size_t bytes = masks_.size() * sizeof(uint32_t);
  if (!image_) {
    image_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R32G32B32A32_UINT,
                                          VkExtent3D{map_[0], map_[1], map_[2]}, kUsage);
    staging_ = std::make_unique<gpu::Buffer>(context_, bytes, VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      image_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
    });
  }
  std::memcpy(staging_->mapped(), masks_.data(), bytes);
  // The barriers order the copy after the frames that read the old map and before the next.
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    compute_barrier(cmd);
    copy_to_whole_image(cmd, staging_->handle(), 0, *image_);
    compute_barrier(cmd);
  });
  stale_ = false;
  return {ms(t1 - t0), ms(Clock::now() - t1)};
}

}  // namespace sparsecast
