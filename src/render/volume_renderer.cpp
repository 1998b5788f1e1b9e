#include "render/volume_renderer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>

#include "util/error.hpp"
#include "gpu/vk_check.hpp"
#include "render/gpu_passes.hpp"

namespace sparsecast {
namespace {

using render_detail::compute_barrier;
using render_detail::prepare_volume_image;
using render_detail::groups;
using render_detail::upload_3d;
using render_detail::words;

VkFormat texture_format(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return VK_FORMAT_R8_UNORM;
    case VoxelType::UInt16:
    case VoxelType::Int16: return VK_FORMAT_R16_UNORM;
    case VoxelType::Float32: return VK_FORMAT_R32_SFLOAT;
  }
  return VK_FORMAT_R8_UNORM;
}

}  // namespace

VolumeRenderer::VolumeRenderer(gpu::Context& context) : context_(context) {
  // The ray caster binds this many storage images (the spec guarantees only 4 per stage).
  const uint32_t storage_images = raycast_storage_images();
  const VkPhysicalDeviceLimits& limits = context_.properties().limits;
  if (limits.maxPerStageDescriptorStorageImages < storage_images || limits.maxDescriptorSetStorageImages < storage_images)
    throw Error("the Vulkan device '" + context_.device_name() + "' binds at most " +
                std::to_string(std::min(limits.maxPerStageDescriptorStorageImages, limits.maxDescriptorSetStorageImages)) +
                " storage images per shader; the ray caster needs " + std::to_string(storage_images));
  VkSamplerCreateInfo info{VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO};
  info.magFilter = info.minFilter = VK_FILTER_NEAREST;  // the occupancy pass's texelFetch (SkipMaps)
  info.addressModeU = info.addressModeV = info.addressModeW = VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE;
  gpu::check_vk(vkCreateSampler(context_.device(), &info, nullptr, &sampler_), "vkCreateSampler");
  info.magFilter = info.minFilter = VK_FILTER_LINEAR;  // the linear filter (Filter::Linear)
  gpu::check_vk(vkCreateSampler(context_.device(), &info, nullptr, &linear_sampler_), "vkCreateSampler");
  lut_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R32G32B32A32_SFLOAT,
                                      VkExtent3D{shader::kLutSize, 1, 1},
                                      VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  upload_lut(std::vector<float>(4 * size_t(shader::kLutSize), 0.0f));
  counters_ = std::make_unique<gpu::Buffer>(context_, sizeof(uint32_t) * shader::kCounterCount,
                                            VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  effects_ = std::make_unique<gpu::Buffer>(context_, sizeof(shader::EffectParams), VK_BUFFER_USAGE_STORAGE_BUFFER_BIT,
                                           true);
  std::memset(effects_->mapped(), 0, effects_->size());
  // Room for the largest 2D transfer function (kMaxTransfer2DRows tables), so that the binding
  // never changes.
  lut2d_ = std::make_unique<gpu::Buffer>(context_, sizeof(float) * 4 * shader::kLutSize * shader::kMaxTransfer2DRows,
                                         VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  std::memset(lut2d_->mapped(), 0, lut2d_->size());
  maps_ = std::make_unique<SkipMaps>(context_, sampler_);
  cells_ = std::make_unique<CellMapImage>(context_);
  const uint32_t sub_texel_bits = std::min(context_.properties().limits.subTexelPrecisionBits, 16u);
  cell_margin_ = std::ldexp(1.0f, -int(sub_texel_bits));
}

bool VolumeRenderer::filters_linearly(VoxelType type) const {
  VkFormatProperties props{};
  vkGetPhysicalDeviceFormatProperties(context_.physical_device(), texture_format(type), &props);
  return (props.optimalTilingFeatures & VK_FORMAT_FEATURE_SAMPLED_IMAGE_FILTER_LINEAR_BIT) != 0;
}

void VolumeRenderer::set_map_builder(MapBuilder builder) {
  if (maps_->ready()) throw Error("internal error: the map builder is chosen before a volume is uploaded");
  maps_ = std::make_unique<SkipMaps>(context_, sampler_, builder);
}

VolumeRenderer::~VolumeRenderer() {
  join_prepared();
  vkDeviceWaitIdle(context_.device());
  pipelines_.clear();
  maps_.reset();
  cells_.reset();
  if (sampler_) vkDestroySampler(context_.device(), sampler_, nullptr);
  if (linear_sampler_) vkDestroySampler(context_.device(), linear_sampler_, nullptr);
}

void VolumeRenderer::upload_volume(const DenseVolume& input, const ValueMapping& mapping,
                                   unsigned block_size) {
  // NaN and +-Inf voxels follow the documented rule (replace_non_finite) here too, whoever the
  // caller is: a NaN texel would make NaN samples, and clamp(NaN) in the table lookup is
  // undefined in GLSL. The copy is made only when there is something to replace.
  std::optional<DenseVolume> replaced;
  if (input.info.type == VoxelType::Float32) {
    const float* f = reinterpret_cast<const float*>(input.data.data());
    if (!std::all_of(f, f + input.info.voxel_count(), [](float x) { return std::isfinite(x); })) {
      replaced = input;
      replace_non_finite(*replaced);
    }
  }
  const DenseVolume& volume = replaced ? *replaced : input;
  const auto& dims = volume.info.dims;
  const uint32_t limit = context_.properties().limits.maxImageDimension3D;
  if (dims[0] > limit || dims[1] > limit || dims[2] > limit)
    throw Error("volume " + format_dims(dims) + " exceeds the device's 3D image limit of " +
                std::to_string(limit) + " per axis (brick files with sparse residency lift this)");
  vkDeviceWaitIdle(context_.device());
  sparse_images_.clear();
  maps_->clear();
  split_ = {};
  coarse_image_.reset();
  lod_.clear();
  lod_image_.reset();
  reader_ = nullptr;
  fine_ = {};
  coarse_ = {};
  info_ = volume.info;
  mapping_ = mapping;
  grid_ = make_block_grid(dims, block_size);

  volume_ = std::make_unique<gpu::Image>(
      context_, VK_IMAGE_TYPE_3D, texture_format(volume.info.type),
      VkExtent3D{dims[0], dims[1], dims[2]}, render_detail::kVolumeImageUsage);
  const size_t texel = voxel_size(volume.info.type);
  const size_t slice_bytes = size_t(dims[0]) * dims[1] * texel;
  upload_3d(context_, *volume_, texel, [&](uint32_t z0, uint32_t count, void* dst) {
    const uint8_t* src = volume.data.data() + size_t(z0) * slice_bytes;
    const size_t bytes = size_t(count) * slice_bytes;
    if (volume.info.type == VoxelType::Int16) {
      // Stored biased by +32768 in R16_UNORM (see texel_value): flipping the sign bit does it.
      auto* d16 = static_cast<uint16_t*>(dst);
      const auto* s16 = reinterpret_cast<const uint16_t*>(src);
      for (size_t i = 0; i < bytes / 2; ++i) d16[i] = uint16_t(s16[i] ^ 0x8000u);
    } else {
      std::memcpy(dst, src, bytes);
    }
  }, render_detail::kVolumeImageLayout);

  block_ranges_ = compute_block_ranges(volume, grid_, mapping_);
  create_maps();
  // Cell skipping needs B = 4 (125 bits per block) and the caller's leave (allow_cell_skipping):
  // the map keeps a copy of the voxels.
  if (block_size == 4 && cells_allowed_)
    cells_->reset(volume, mapping_, grid_.map);
  else
    cells_->clear();
}

// The skip maps for grid_ from block_ranges_, which they take.
void VolumeRenderer::create_maps() {
  maps_->reset(grid_, std::move(block_ranges_));
  block_ranges_ = {};
}

ResidencyStats VolumeRenderer::upload_sparse(const ScvReader& reader, uint32_t level, const ValueMapping& mapping,
                                             unsigned block_size, const std::vector<uint8_t>& resident,
                                             const VolumeSplit& split, const CoarseStandIn* coarse,
                                             LevelSummaries summaries) {
  const scv::Level& lv = reader.levels().at(level);
  const Dims dims = lv.dims;
  vkDeviceWaitIdle(context_.device());
  volume_.reset();
  sparse_images_.clear();
  // The previous volume's maps (its grid may differ): update_residency below then leaves the new
  // block ranges for create_maps instead of uploading them into the old images.
  maps_->clear();
  cells_->clear();
  coarse_image_.reset();
  lod_.clear();
  lod_image_.reset();
  if (!split.possible) throw Error("the level cannot be split into sparse images: " + split.why_not);
  if (split.images > shader::kMaxVolumeImages) throw Error("internal error: too many volume images");
  split_ = split;
  info_.dims = dims;
  info_.type = reader.header().type;
  info_.spacing = reader.header().spacing * double(1u << level);
  mapping_ = mapping;
  grid_ = make_block_grid(dims, block_size);
  reader_ = &reader;
  fine_ = {};
  coarse_ = {};
  fine_.level = level;
  fine_.bricks = make_brick_grid(dims, reader.header().brick);
  for (uint32_t k = 0; k < split_.images; ++k) {
    sparse_images_.push_back(std::make_unique<gpu::SparseImage>(
        context_, texture_format(info_.type), VkExtent3D{dims[0], dims[1], split_.depth(k, dims[2])},
        render_detail::kVolumeImageUsage));
    const VkExtent3D page = sparse_images_.back()->page_shape();
    if (page.width != fine_.bricks.brick[0] || page.height != fine_.bricks.brick[1] || page.depth != fine_.bricks.brick[2])
      throw Error("the device's sparse page shape " + std::to_string(page.width) + "x" + std::to_string(page.height) +
                  "x" + std::to_string(page.depth) + " differs from the file's brick shape " + format_dims(fine_.bricks.brick));
  }
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    for (const auto& image : sparse_images_) prepare_volume_image(cmd, image->handle());
  });
  const char* copy_only = std::getenv("SPARSECAST_COPY_UPLOAD");
  direct_upload_ = release_host_pages_ = false;
  if (allow_direct_upload_ && !(copy_only && std::string(copy_only) == "1") && sparse_images_[0]->host_mappable()) {
    const auto probe = gpu::SparseImage::probe_direct_writes(context_, texture_format(info_.type), voxel_size(info_.type),
                                                             render_detail::kVolumeImageUsage,
                                                             render_detail::kVolumeImageLayout);
    direct_upload_ = probe.direct;
    release_host_pages_ = probe.release;
  }
  if (summaries.ranges.empty()) {
    fine_.summary_grid = make_block_grid(dims, reader.header().block_size);
    fine_.summary_ranges = reader.read_block_ranges(level, mapping_);
  } else {
    fine_.summary_grid = summaries.grid;
    fine_.summary_ranges = std::move(summaries.ranges);
  }
  // Merged summaries may be no coarser than the renderer's blocks: a block's range is the merge
  // of the summary blocks that start in it.
  if (fine_.summary_ranges.size() != fine_.summary_grid.block_count() || fine_.summary_grid.volume != dims ||
      fine_.summary_grid.block > grid_.block || grid_.block % fine_.summary_grid.block)
    throw Error("internal error: block summaries of the wrong size");
  fine_.resident.assign(fine_.bricks.brick_count(), 0);
  // The stand-in first: update_residency then derives the block ranges once, for both levels.
  ResidencyStats stats;
  if (coarse) {
    const auto t0 = std::chrono::steady_clock::now();
    coarse_.level = coarse->level;
    if (coarse_.level <= level || coarse_.level >= reader.levels().size())
      throw Error("internal error: the coarse stand-in must be a coarser level of the file");
    const Dims cdims = reader.levels()[coarse_.level].dims;
    coarse_.bricks = make_brick_grid(cdims, reader.header().brick);
    if (coarse->resident.size() != coarse_.bricks.brick_count()) throw Error("internal error: coarse mask size");
    coarse_image_ = std::make_unique<gpu::SparseImage>(context_, texture_format(info_.type),
                                                       VkExtent3D{cdims[0], cdims[1], cdims[2]},
                                                       render_detail::kVolumeImageUsage);
    context_.submit_and_wait([&](VkCommandBuffer cmd) { prepare_volume_image(cmd, coarse_image_->handle()); });
    coarse_.resident = coarse->resident;
    std::vector<uint32_t> list;
    for (uint32_t i = 0; i < coarse_.resident.size(); ++i)
      if (coarse_.resident[i]) list.push_back(i);
    const BrickUpload uploaded = upload_coarse_bricks(list);
    if (coarse->summaries.ranges.empty()) {
      coarse_.summary_grid = make_block_grid(cdims, reader.header().block_size);
      coarse_.summary_ranges = reader.read_block_ranges(coarse_.level, mapping_);
    } else {
      coarse_.summary_grid = coarse->summaries.grid;
      coarse_.summary_ranges = coarse->summaries.ranges;
    }
    if (coarse_.summary_ranges.size() != coarse_.summary_grid.block_count() || coarse_.summary_grid.volume != cdims)
      throw Error("internal error: coarse block summaries of the wrong size");
    stats.bricks_bound += list.size() - uploaded.failed.size();
    stats.bricks_failed += uploaded.failed.size();
    stats.coarse_bricks_failed = uploaded.failed.size();
    stats.bytes_uploaded += uploaded.bytes_uploaded;
    if (stats.first_error.empty()) stats.first_error = uploaded.first_error;
    stats.upload_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }
  stats.add(update_residency(resident));
  create_maps();
  // The GPU holds the block ranges now; update_residency derives them again from the summaries.
  block_ranges_ = {};
  return stats;
}

uint64_t VolumeRenderer::overhead_bytes(const Dims& dims, unsigned block_size, bool multires, const Dims& coarse_dims,
                                        unsigned summary_block, unsigned coarse_summary_block, bool octant_maps) {
  const uint64_t blocks = make_block_grid(dims, block_size).block_count();
  const uint64_t summaries = make_block_grid(dims, summary_block).block_count();
  uint64_t bytes = blocks * (4 + 3) + summaries * 4;
  if (octant_maps) bytes += blocks * 8;
  if (multires) bytes += blocks * 2 + make_block_grid(coarse_dims, coarse_summary_block).block_count() * 4;
  return bytes;
}


void VolumeRenderer::apply_multires_ranges() {
  const double scale = coarse_scale();
  multires_block_ranges(fine_, coarse_, grid_, scale, block_ranges_, lod_, SampleApron{sparse_apron_},
                        residency_prefix_.empty() ? nullptr : &residency_prefix_);
  count_uncovered();
  const VkExtent3D map_extent{grid_.map[0], grid_.map[1], grid_.map[2]};
  if (!lod_image_)
    lod_image_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, map_extent,
                                              VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  const size_t map_slice = size_t(grid_.map[0]) * grid_.map[1];
  upload_3d(context_, *lod_image_, 1, [&](uint32_t z0, uint32_t count, void* dst) {
    std::memcpy(dst, lod_.data() + z0 * map_slice, count * map_slice);
  }, VK_IMAGE_LAYOUT_GENERAL);
  if (maps_->ready()) {  // maps exist: refresh the block ranges they are built from
    maps_->update_ranges(std::move(block_ranges_));
    block_ranges_ = {};
  }
}

void VolumeRenderer::count_uncovered() {
  uncovered_blocks_ = 0;
  if (residency_prefix_.empty()) return;
  // Summaries merged at the renderer's block size (what plan_stream gives) are used as they are.
  std::vector<uint32_t> merged;
  const std::vector<uint32_t>& fine = fine_.summary_grid.block == grid_.block
                                          ? fine_.summary_ranges
                                          : (merged = merge_block_ranges(fine_.summary_ranges, fine_.summary_grid, grid_));
  for (size_t i = 0; i < fine.size(); ++i)
    uncovered_blocks_ += range_occupied(fine[i], residency_prefix_) && block_ranges_[i] == kBlockNotResident;
}

void VolumeRenderer::upload_lut(const std::vector<float>& lut) {
  upload_3d(context_, *lut_, 4 * sizeof(float), [&](uint32_t, uint32_t, void* dst) {
    std::memcpy(dst, lut.data(), lut.size() * sizeof(float));
  }, VK_IMAGE_LAYOUT_GENERAL);
}

MapBuildTimes VolumeRenderer::set_lut(const std::vector<float>& lut) {
  if (lut.size() != 4 * size_t(shader::kLutSize)) throw Error("transfer-function table has the wrong size");
  if (!volume_ && !sparse()) throw Error("no volume uploaded");
  vkDeviceWaitIdle(context_.device());
  upload_lut(lut);
  std::vector<uint32_t> prefix = opacity_prefix(lut);
  cells_->set_table(prefix);  // also while there is no map: a later volume starts from the current table
  return maps_->build(prefix);
}

std::vector<uint8_t> VolumeRenderer::read_occupancy() const { return maps_->read_occupancy(); }
std::vector<uint8_t> VolumeRenderer::read_distance() const { return maps_->read_distance(); }

}  // namespace sparsecast
