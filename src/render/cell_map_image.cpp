#include "render/cell_map_image.hpp"

#include <bit>
#include <chrono>

#include "util/error.hpp"
#include "render/gpu_passes.hpp"

namespace sparsecast {

using namespace render_detail;

CellMapImage::CellMapImage(gpu::Context& context)
    : context_(context), stand_in_(make_host_map_image(context_, VK_FORMAT_R32G32B32A32_UINT, VkExtent3D{1, 1, 1})) {}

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
  if (!image_) image_ = make_host_map_image(context_, VK_FORMAT_R32G32B32A32_UINT, VkExtent3D{map_[0], map_[1], map_[2]});
  upload_whole_image(context_, staging_,
                     {reinterpret_cast<const uint8_t*>(masks_.data()), masks_.size() * sizeof(uint32_t)}, *image_);
  stale_ = false;
  last_ = {ms(t1 - t0), ms(Clock::now() - t1)};
  return last_;
}

}  // namespace sparsecast
