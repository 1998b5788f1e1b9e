#include "render/volume_renderer.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <string>
#include <cstring>
#include <functional>
#include <optional>

#include "core/error.hpp"
#include <tbb/parallel_for.h>
#include "gpu/timestamp_pool.hpp"
#include "gpu/vk_check.hpp"
#include "raycast_noeffects_spv.h"
#include "render/gpu_passes.hpp"
#include "raycast_spv.h"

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

constexpr VkDescriptorType kRaycastBindings[] = {
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingVolume (see kVolumeImageUsage)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingLut (kLutSize x 1, RGBA32F)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingOutput
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingCounters
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingSkipMap
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingVolume1 .. (images 1 .. 7 of a split volume)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingCoarseVolume
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingLodMap
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingEffects
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingLut2D
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,  // kBindingVolumeSampled .. (the linear filter)
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingOctantMap (R8_UINT, the 8 maps stacked along z)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingCellMap (RGBA32_UINT, 125 cell bits per block)
};
// The Morton order of raycast.comp's main() decodes three bits per axis.
static_assert(shader::kRayCastLocalSizeX == 8 && shader::kRayCastLocalSizeY == 8);
static_assert(shader::kBindingCoarseVolume == 12 && shader::kBindingLodMap == 13 && shader::kBindingEffects == 14 &&
              shader::kBindingLut2D == 15);
static_assert(shader::kBindingVolume == 0 && shader::kBindingLut == 1 &&
              shader::kBindingOutput == 2 && shader::kBindingCounters == 3 &&
              shader::kBindingSkipMap == 4 && shader::kBindingVolume1 == 5 &&
              shader::kBindingVolumeSampled == 16 && shader::kBindingOctantMap == 24 &&
              shader::kBindingCellMap == 25 && std::size(kRaycastBindings) == shader::kBindingCellMap + 1);

shader::vec4 v4(Vec3 v, double w = 0.0) { return {float(v.x), float(v.y), float(v.z), float(w)}; }
shader::vec3 v3(Vec3 v) { return {float(v.x), float(v.y), float(v.z)}; }

}  // namespace

shader::RayCastParams make_raycast_params(const VolumeInfo& volume, const ViewRays& rays,
                                          const ValueMapping& mapping,
                                          const RenderSettings& settings, unsigned block_size) {
  validate(settings);
  shader::RayCastParams p{};
  const Vec3 dims{double(volume.dims[0]), double(volume.dims[1]), double(volume.dims[2])};
  p.eye = v3(rays.eye);
  p.inv_block_size = 1.0f / float(block_size);  // B = 1, 2, 4, 8, 16: exact
  p.forward = v3(rays.forward);
  p.max_dim = float(max_component(dims));
  p.right = v3(rays.right);
  p.sampling = float(settings.sampling);
  p.up = v3(rays.up);
  p.ert_threshold = float(settings.ert_threshold);
  p.dims = v3(dims);
  p.lut_scale = float(mapping.scale);
  p.lut_offset = float(mapping.offset);
  p.image_size = {settings.width, settings.height};
  p.flags = rays.ortho ? shader::kFlagOrthographic : 0u;
  p.slab_depth = 0u;
  return p;
}

shader::EffectParams make_effect_params(const ViewRays& rays, const ValueMapping& mapping, const Effects& e) {
  shader::EffectParams p{};
  p.material = {float(e.ambient), float(e.diffuse), float(e.specular), float(e.shininess)};
  p.spacing = v4(rays.spacing);
  double table_max = 1.0;
  const std::vector<float> table = build_gradient_table(e, shader::kGradientLutSize, table_max);
  const double data_per_texel = mapping.scale * (mapping.hi - mapping.lo) / double(shader::kLutSize - 1);
  const double index_scale = double(shader::kGradientLutSize - 1) / table_max * data_per_texel;
  // The shader multiplies |grad| (texel values per world unit, float) by this: it must be a
  // normal float, or the lookup would read entry 0 (underflow) or form inf * 0 = NaN (overflow).
  if (e.gradient_opacity && !(index_scale >= 1e-30 && index_scale <= 1e30))
    throw Error("gradient_opacity: magnitudes up to " + std::to_string(table_max) +
                " do not fit this volume's value scale (table entries per unit gradient " + std::to_string(index_scale) +
                "); give the magnitudes in data units per world unit");
  p.gradient_map = {float(index_scale), float(data_per_texel), 0, 0};
  const std::vector<Light> lights = effective_lights(e);
  p.counts = {uint32_t(lights.size()), e.jitter_seed, 0, 0};
  for (size_t l = 0; l < lights.size(); ++l) {
    p.light_direction[l] = v4(lights[l].headlight ? Vec3{0, 0, 0} : normalize(lights[l].direction),
                              lights[l].headlight ? 1.0 : 0.0);
    p.light_colour[l] = {float(lights[l].colour[0]), float(lights[l].colour[1]), float(lights[l].colour[2]), 0};
  }
  std::memcpy(p.gradient_lut, table.data(), table.size() * sizeof(float));
  if (e.transfer_2d) {
    p.transfer_2d = {uint32_t(e.transfer_2d_rows.size()), 0, 0, 0};
    float* g = &p.transfer_2d_gradients[0].x;
    for (size_t r = 0; r < e.transfer_2d_gradients.size(); ++r) g[r] = float(e.transfer_2d_gradients[r]);
  }
  return p;
}

VolumeRenderer::VolumeRenderer(gpu::Context& context) : context_(context) {
  // The ray caster binds this many storage images (the spec guarantees only 4 per stage).
  const uint32_t storage_images = uint32_t(std::count(std::begin(kRaycastBindings), std::end(kRaycastBindings),
                                                      VK_DESCRIPTOR_TYPE_STORAGE_IMAGE));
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

static double VolumeRenderer_coarse_scale(uint32_t fine_level, uint32_t coarse_level) {
  return 1.0 / double(1u << (coarse_level - fine_level));
}

void VolumeRenderer::apply_multires_ranges() {
  const double scale = VolumeRenderer_coarse_scale(fine_.level, coarse_.level);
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

gpu::Bindings VolumeRenderer::raycast_bindings(EssMode ess, Filter filter) const {
  gpu::Bindings p;
  p.storage_image(shader::kBindingLut, lut_->view());
  p.buffer(shader::kBindingCounters, counters_->handle(), counters_->size());
  p.buffer(shader::kBindingEffects, effects_->handle(), effects_->size());
  p.buffer(shader::kBindingLut2D, lut2d_->handle(), lut2d_->size());
  p.storage_image(shader::kBindingVolume, volume_view(0));
  // Images 1.. of a split volume; unused slots repeat image 0 (valid descriptors, never read).
  for (uint32_t k = 1; k < shader::kMaxVolumeImages; ++k)
    p.storage_image(shader::kBindingVolume1 + k - 1, volume_view(k < volume_images() ? k : 0));
  // Multi-resolution bindings; without a stand-in they repeat valid images and are never read.
  // The linear sampler only where the linear filter reads (a format without linear filtering
  // must not meet a linear sampler even in a binding the exact variant never reads).
  for (uint32_t k = 0; k < shader::kMaxVolumeImages; ++k)
    p.sampled_image(shader::kBindingVolumeSampled + k, volume_view(k < volume_images() ? k : 0),
                    filter == Filter::Linear ? linear_sampler_ : sampler_, render_detail::kVolumeImageLayout);
  p.storage_image(shader::kBindingCoarseVolume, coarse_image_ ? coarse_image_->view() : volume_view(0));
  p.storage_image(shader::kBindingLodMap, lod_image_ ? lod_image_->view() : maps_->occupancy().view());
  // Block ESS reads the occupancy map, Chebyshev ESS the distance map; without skipping the
  // binding is unused but still valid.
  const gpu::Image& map = ess == EssMode::Block ? maps_->occupancy() : maps_->distance();
  p.storage_image(shader::kBindingOctantMap, maps_->octants().view());
  p.storage_image(shader::kBindingCellMap, cells_->image().view());
  p.storage_image(shader::kBindingSkipMap, map.view());
  p.storage_image(shader::kBindingOutput, output_->view());
  return p;
}

// Keyed by every specialisation constant, the volume's (split images, stand-in) included: a new
// volume or table reuses the pipelines it finds (resources are given at record time).
VolumeRenderer::PipelineKey VolumeRenderer::pipeline_key(bool count_samples, const RenderSettings& s, uint32_t images,
                                                         bool multires) const {
  const Effects& e = s.effects;
  return {count_samples, s.early_ray_termination, s.ess, e.shading, e.gradient_opacity, e.jitter, e.transfer_2d,
          without_effect_code_, images, multires, s.filter, uses_cells(s, multires)};
}

std::unique_ptr<gpu::ComputePipeline> VolumeRenderer::make_pipeline(bool count_samples, const RenderSettings& s,
                                                                    uint32_t images, bool multires) const {
  const Effects& e = s.effects;
  const gpu::SpecializationValue spec[] = {
      {shader::kSpecCountSamples, count_samples ? 1u : 0u},
      {shader::kSpecEarlyRayTermination, s.early_ray_termination ? 1u : 0u},
      {shader::kSpecEmptySpaceSkipping, s.ess != EssMode::None ? 1u : 0u},
      {shader::kSpecVolumeImages, images},
      {shader::kSpecMultiResolution, multires ? 1u : 0u},
      {shader::kSpecShading, e.shading ? 1u : 0u},
      {shader::kSpecGradientOpacity, e.gradient_opacity ? 1u : 0u},
      {shader::kSpecJitter, e.jitter ? 1u : 0u},
      {shader::kSpecTransfer2D, e.transfer_2d ? 1u : 0u},
      {shader::kSpecFilter, s.filter == Filter::Linear ? shader::kFilterLinear : shader::kFilterExact},
      {shader::kSpecAnisotropic, s.ess == EssMode::Anisotropic ? 1u : 0u},
      {shader::kSpecCellMap, uses_cells(s, multires) ? 1u : 0u},
      {shader::kSpecCellMargin, std::bit_cast<uint32_t>(cell_margin_)}};
  // The build without effect code has no constants 5..7 (Vulkan ignores unknown ids).
  const std::span<const uint32_t> spirv = without_effect_code_ ? words(raycast_noeffects_spv) : words(raycast_spv);
  return std::make_unique<gpu::ComputePipeline>(context_, spirv, kRaycastBindings,
                                                uint32_t(sizeof(shader::RayCastParams)), spec);
}

void VolumeRenderer::prepare_pipeline(const RenderSettings& s, uint32_t images, bool multires) {
  join_prepared();
  const PipelineKey key = pipeline_key(false, s, images, multires);
  if (pipelines_.count(key)) return;
  prepared_key_ = key;
  // Compiling takes ~0.4 s on lavapipe; meanwhile the caller uploads. Only this thread touches
  // prepared_ until join_prepared(); a failure here is left for the frame to report.
  preparing_ = std::thread([this, s, images, multires] {
    try {
      prepared_ = make_pipeline(false, s, images, multires);
    } catch (...) {
      prepared_.reset();
    }
  });
}

void VolumeRenderer::join_prepared() {
  if (!preparing_.joinable()) return;
  preparing_.join();
  if (prepared_) pipelines_[prepared_key_] = std::move(prepared_);
}

const gpu::ComputePipeline& VolumeRenderer::raycast_pipeline(bool count_samples, const RenderSettings& s) {
  join_prepared();
  auto& slot = pipelines_[pipeline_key(count_samples, s, volume_images(), multires())];
  if (!slot) slot = make_pipeline(count_samples, s, volume_images(), multires());
  return *slot;
}

void VolumeRenderer::ensure_output(unsigned width, unsigned height) {
  // The image only grows: a frame writes the pixels below its own size (the shader returns for
  // the rest) and the readback copies just them, so a viewer that alternates between reduced
  // and full resolution keeps one image instead of reallocating 2 x 16 bytes a pixel each time.
  if (output_ && output_->extent().width >= width && output_->extent().height >= height) return;
  if (output_) width = std::max(width, output_->extent().width), height = std::max(height, output_->extent().height);
  vkDeviceWaitIdle(context_.device());
  output_ = std::make_unique<gpu::Image>(
      context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R32G32B32A32_SFLOAT, VkExtent3D{width, height, 1},
      VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT);
  readback_ = std::make_unique<gpu::Buffer>(context_, VkDeviceSize(width) * height * 16,
                                            VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    output_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
}

void VolumeRenderer::prepare_skipping(const ViewRays& rays, const RenderSettings& s) {
  const uint8_t octants = view_octants(rays);
  if (s.ess == EssMode::Anisotropic && maps_->ready() && !maps_->octants_ready(octants)) {
    vkDeviceWaitIdle(context_.device());
    octant_ms_ = maps_->build_octants(octants);
  }
  if (may_use_cells(s, multires()) && !cells_->ready() && cells_->has_table()) {
    vkDeviceWaitIdle(context_.device());
    cell_times_ = cells_->build();
  }
}

shader::RayCastParams VolumeRenderer::params_for(const ViewRays& rays, const RenderSettings& s) const {
  if (!volume_ && !sparse()) throw Error("no volume uploaded");
  if (sparse() && s.ess == EssMode::None)
    throw Error("a sparse volume renders with --ess block, chebyshev or anisotropic: without a skip map, rays would read "
                "pages that are not bound");
  if (sparse() && s.effects.apron_voxels() > sparse_apron_)
    throw Error("internal error: the sparse volume was uploaded for an apron of " + std::to_string(sparse_apron_) +
                " voxel(s), but the effects read " + std::to_string(s.effects.apron_voxels()));
  if (without_effect_code_ && s.effects.any()) throw Error("internal error: effects asked of the build without them");
  if (s.filter == Filter::Linear && !filters_linearly(info_.type))
    throw Error("the Vulkan device '" + context_.device_name() + "' cannot filter " +
                std::string(voxel_type_name(info_.type)) + " images linearly: use --filter exact");
  shader::RayCastParams p = make_raycast_params(info_, rays, mapping_, s, grid_.block);
  p.slab_depth = sparse() ? split_.slab_depth : 0u;
  if (s.effects.any()) *static_cast<shader::EffectParams*>(effects_->mapped()) = make_effect_params(rays, mapping_, s.effects);
  if (s.effects.transfer_2d) {
    const std::vector<float> lut2d = build_transfer_2d_lut(s.effects, mapping_, shader::kLutSize);
    std::memcpy(lut2d_->mapped(), lut2d.data(), lut2d.size() * sizeof(float));
  }
  if (coarse_image_) {
    const Dims& cd = coarse_.bricks.dims;
    p.coarse_dims = {float(cd[0]), float(cd[1]), float(cd[2])};
    p.coarse_scale = float(VolumeRenderer_coarse_scale(fine_.level, coarse_.level));
  }
  return p;
}

void VolumeRenderer::record_frame(VkCommandBuffer cmd, const gpu::ComputePipeline& p,
                                  const shader::RayCastParams& params, const RenderSettings& s) const {
  p.record(cmd, raycast_bindings(s.ess, s.filter), &params);
  vkCmdDispatch(cmd, groups(params.image_size.x, shader::kRayCastLocalSizeX),
                groups(params.image_size.y, shader::kRayCastLocalSizeY), 1);
  compute_barrier(cmd);
}

ImageRGBA VolumeRenderer::render(const ViewRays& rays, const RenderSettings& s) {
  ImageRGBA image;
  render(rays, s, image);
  return image;
}

void VolumeRenderer::render(const ViewRays& rays, const RenderSettings& s, ImageRGBA& image) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  ensure_output(s.width, s.height);
  const auto& p = raycast_pipeline(false, s);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    record_frame(cmd, p, params, s);
    VkBufferImageCopy region{};
    region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    region.imageExtent = {s.width, s.height, 1};
    output_->transition(cmd, VK_IMAGE_LAYOUT_GENERAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    vkCmdCopyImageToBuffer(cmd, output_->handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                           readback_->handle(), 1, &region);
    output_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_IMAGE_LAYOUT_GENERAL);
    compute_barrier(cmd);
  });
  image.width = s.width, image.height = s.height;
  image.pixels.resize(size_t(s.width) * s.height * 4);  // keeps its capacity between frames
  std::memcpy(image.pixels.data(), readback_->mapped(), image.pixels.size() * sizeof(float));
}

std::vector<double> VolumeRenderer::time_frames(const ViewRays& rays, const RenderSettings& s,
                                                unsigned frames) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  ensure_output(s.width, s.height);
  const auto& p = raycast_pipeline(false, s);
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record_frame(cmd, p, params, s); });  // warm-up
  gpu::TimestampPool timestamps(context_, 2 * frames);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    timestamps.record_reset(cmd);
    for (unsigned f = 0; f < frames; ++f) {
      timestamps.record(cmd, 2 * f, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
      record_frame(cmd, p, params, s);
      timestamps.record(cmd, 2 * f + 1, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT);
    }
  });
  return timestamps.read_pair_durations_ms();
}

FrameCounters VolumeRenderer::count(const ViewRays& rays, const RenderSettings& s) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  ensure_output(s.width, s.height);
  const auto& p = raycast_pipeline(true, s);
  std::memset(counters_->mapped(), 0, counters_->size());
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record_frame(cmd, p, params, s); });
  const auto* c = static_cast<const uint32_t*>(counters_->mapped());
  const auto wide = [&](uint32_t low) { return (uint64_t(c[low + 1]) << 32) | c[low]; };
  FrameCounters out;
  out.volume_samples = wide(shader::kCounterVolumeSamplesLow);
  out.map_samples = wide(shader::kCounterMapSamplesLow);
  out.skipped_samples = wide(shader::kCounterSkippedLow);
  out.rays = c[shader::kCounterRays];
  return out;
}

}  // namespace sparsecast
