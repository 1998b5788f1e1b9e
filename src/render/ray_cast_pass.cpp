#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>
#include <iterator>

#include "util/error.hpp"
#include "gpu/timestamp_pool.hpp"
#include "gpu/vk_check.hpp"
#include "raycast_noeffects_spv.h"
#include "raycast_spv.h"
#include "render/gpu_passes.hpp"
#include "render/ray_cast_pass.hpp"
#include "render/tile_cull.hpp"

// The ray-cast pass (ray_cast_pass.hpp): its parameters, bindings, pipelines (one per set of
// specialisation constants, built ahead on a worker) and frames (render, time, count).
namespace sparsecast {
namespace {

using render_detail::compute_barrier;
using render_detail::groups;
using render_detail::words;

constexpr VkDescriptorType kRaycastBindings[] = {
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingVolume (see kVolumeImageUsage)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingLut (kLutSize x kMaxDrawnChannels, RGBA32F)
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
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingColumnMap (R8_UINT, stacked as the octant map)
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingChannels (ChannelParams)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingChannelMasks (R8_UINT over blocks)
    VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,          // kBindingTiles (tile culling's list)
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingNeighbours (render/neighbour_texels.hpp)
};
// The Morton order of raycast.comp's main() decodes three bits per axis.
static_assert(shader::kRayCastLocalSizeX == 8 && shader::kRayCastLocalSizeY == 8);
static_assert(shader::kBindingCoarseVolume == 12 && shader::kBindingLodMap == 13 && shader::kBindingEffects == 14 &&
              shader::kBindingLut2D == 15);
static_assert(shader::kBindingVolume == 0 && shader::kBindingLut == 1 &&
              shader::kBindingOutput == 2 && shader::kBindingCounters == 3 &&
              shader::kBindingSkipMap == 4 && shader::kBindingVolume1 == 5 &&
              shader::kBindingVolumeSampled == 16 && shader::kBindingOctantMap == 24 &&
              shader::kBindingCellMap == 25 && shader::kBindingColumnMap == 26 &&
              shader::kBindingChannels == 27 && shader::kBindingChannelMasks == 28 &&
              shader::kBindingTiles == 29 && shader::kBindingNeighbours == 30 &&
              std::size(kRaycastBindings) == shader::kBindingNeighbours + 1);

static_assert(uint32_t(BlendMode::Composite) == shader::kBlendComposite && uint32_t(BlendMode::Mip) == shader::kBlendMip &&
              uint32_t(BlendMode::Average) == shader::kBlendAverage &&
              uint32_t(BlendMode::Additive) == shader::kBlendAdditive &&
              uint32_t(BlendMode::MinIp) == shader::kBlendMinIp);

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
  p.flags = (rays.ortho ? shader::kFlagOrthographic : 0u) | (settings.clip.any() ? shader::kFlagClip : 0u);
  p.slab_depth = 0u;
  return p;
}

shader::EffectParams make_effect_params(const ViewRays& rays, const ValueMapping& mapping, const RenderSettings& s) {
  const Effects& e = s.effects;
  const Clip& clip = s.clip;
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
  // The iso position in float: the shader compares each sample's float table position with it,
  // and a value beyond the float range (validated finite in double) becomes +-inf, which compares
  // as "no sample reaches it" or "every sample does", as the double would.
  const float iso = s.blend == BlendMode::Iso ? float(iso_table_position(s.iso_value, mapping)) : 0.0f;
  p.gradient_map = {float(index_scale), float(data_per_texel), iso, 0};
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
  // The clip in texel space (raycast_clip.glsl), from the same double values the oracle uses.
  validate(clip);
  const TexelClip t = texel_clip(clip, rays.spacing);
  p.clip_counts = {uint32_t(t.planes.size()), t.has_box ? 1u : 0u, 0, 0};
  if (t.has_box) p.clip_box_lo = v4(t.lo), p.clip_box_hi = v4(t.hi);
  for (size_t k = 0; k < t.planes.size(); ++k)
    p.clip_planes[k] = {float(t.planes[k][0]), float(t.planes[k][1]), float(t.planes[k][2]), float(t.planes[k][3])};
  return p;
}

RayCastPass::RayCastPass(gpu::Context& context) : context_(context) {
  // The ray caster binds this many storage images (the spec guarantees only 4 per stage).
  const auto storage_images =
      uint32_t(std::count(std::begin(kRaycastBindings), std::end(kRaycastBindings), VK_DESCRIPTOR_TYPE_STORAGE_IMAGE));
  const VkPhysicalDeviceLimits& limits = context_.properties().limits;
  if (limits.maxPerStageDescriptorStorageImages < storage_images || limits.maxDescriptorSetStorageImages < storage_images)
    throw Error("the Vulkan device '" + context_.device_name() + "' binds at most " +
                std::to_string(std::min(limits.maxPerStageDescriptorStorageImages, limits.maxDescriptorSetStorageImages)) +
                " storage images per shader; the ray caster needs " + std::to_string(storage_images));
  VkSamplerCreateInfo info{VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO};
  info.magFilter = info.minFilter = VK_FILTER_NEAREST;  // the occupancy pass's texelFetch (SkipMaps)
  info.addressModeU = info.addressModeV = info.addressModeW = VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE;
  gpu::check_vk(vkCreateSampler(context_.device(), &info, nullptr, &sampler_), "vkCreateSampler");
  // The linear filter (Filter::Linear). Every read is textureLod(..., 0.0) with maxLod 0, so
  // lambda = 0: magnification, and magFilter alone filters on every conformant device. minFilter
  // is NEAREST because on lavapipe min == mag lets a dense R8 image take llvmpipe's 8-bit
  // fixed-point path (lp_bld_sample_soa.c, use_aos: with explicit LODs it requires min == mag),
  // while sparse images always take the float path (use_aos is off for sparse resources); with
  // min != mag both take the float path, so a brick file's sparse images and the raw volume's dense
  // image give the same bits (issue 26, one picture per volume), and dense frames are ~5 % faster.
  info.magFilter = VK_FILTER_LINEAR;
  info.minFilter = VK_FILTER_NEAREST;
  gpu::check_vk(vkCreateSampler(context_.device(), &info, nullptr, &linear_sampler_), "vkCreateSampler");
  lut_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R32G32B32A32_SFLOAT,
                                      VkExtent3D{shader::kLutSize, shader::kMaxDrawnChannels, 1},
                                      VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  set_lut(std::vector<float>(4 * size_t(shader::kLutSize), 0.0f));
  counters_ = std::make_unique<gpu::Buffer>(context_, sizeof(uint32_t) * shader::kCounterCount,
                                            VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  effects_ = std::make_unique<gpu::Buffer>(context_, sizeof(shader::EffectParams), VK_BUFFER_USAGE_STORAGE_BUFFER_BIT,
                                           true);
  std::memset(effects_->mapped(), 0, effects_->size());
  static_cast<shader::EffectParams*>(effects_->mapped())->table_prefix = {table_prefix_, 0, 0, 0};
  // Room for the largest 2D transfer function (kMaxTransfer2DRows tables), so that the binding
  // never changes.
  lut2d_ = std::make_unique<gpu::Buffer>(context_, sizeof(float) * 4 * shader::kLutSize * shader::kMaxTransfer2DRows,
                                         VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  std::memset(lut2d_->mapped(), 0, lut2d_->size());
  channels_ = std::make_unique<gpu::Buffer>(context_, sizeof(shader::ChannelParams), VK_BUFFER_USAGE_STORAGE_BUFFER_BIT,
                                            true);
  std::memset(channels_->mapped(), 0, channels_->size());
  if (const char* e = std::getenv("SPARSECAST_TILE_CULLING")) culling_off_by_env_ = std::string(e) == "0";
  dispatch_threads_ = context_.dispatch_threads();
  tiles_ = std::make_unique<gpu::Buffer>(context_, sizeof(uint32_t) * shader::kTileListRow,
                                         VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  const uint32_t sub_texel_bits = std::min(context_.properties().limits.subTexelPrecisionBits, 16u);
  cell_margin_ = std::ldexp(1.0f, -int(sub_texel_bits));
}

RayCastPass::~RayCastPass() {
  join_prepared();
  vkDeviceWaitIdle(context_.device());
  pipelines_.clear();
  if (sampler_) vkDestroySampler(context_.device(), sampler_, nullptr);
  if (linear_sampler_) vkDestroySampler(context_.device(), linear_sampler_, nullptr);
}

std::span<const VkDescriptorType> RayCastPass::binding_types() { return kRaycastBindings; }

void RayCastPass::set_lut(const std::vector<float>& lut) {
  const size_t table = 4 * size_t(shader::kLutSize);
  if (lut.empty() || lut.size() % table != 0 || lut.size() / table > shader::kMaxDrawnChannels)
    throw Error("transfer-function table has the wrong size");
  // Rows past the tables given stay zero (never read: kChannels rows are).
  std::vector<float> rows(table * shader::kMaxDrawnChannels, 0.0f);
  std::copy(lut.begin(), lut.end(), rows.begin());
  // Table 0's first n entries with opacity exactly 0 (shared_types.h, EffectParams::table_prefix).
  uint32_t n = 0;
  while (n < shader::kLutSize && lut[4 * size_t(n) + 3] == 0.0f) ++n;
  table_prefix_ = n >= 2 ? float(n - 1) : -1.0f;
  if (effects_) static_cast<shader::EffectParams*>(effects_->mapped())->table_prefix = {table_prefix_, 0, 0, 0};
  render_detail::upload_3d(context_, *lut_, 4 * sizeof(float), [&](uint32_t, uint32_t, void* dst) {
    std::memcpy(dst, rows.data(), rows.size() * sizeof(float));
  }, VK_IMAGE_LAYOUT_GENERAL);
}

void RayCastPass::set_channels(const shader::ChannelParams& channels) {
  *static_cast<shader::ChannelParams*>(channels_->mapped()) = channels;
}

void RayCastPass::set_effects(const ViewRays& rays, const ValueMapping& mapping, const RenderSettings& s) {
  const Effects& effects = s.effects;
  if (effects.any() || s.clip.any() || s.blend == BlendMode::Iso)
    *static_cast<shader::EffectParams*>(effects_->mapped()) = make_effect_params(rays, mapping, s);
  static_cast<shader::EffectParams*>(effects_->mapped())->table_prefix = {table_prefix_, 0, 0, 0};
  if (effects.transfer_2d) {
    const std::vector<float> lut2d = build_transfer_2d_lut(effects, mapping, shader::kLutSize);
    std::memcpy(lut2d_->mapped(), lut2d.data(), lut2d.size() * sizeof(float));
  }
}

gpu::Bindings RayCastPass::bindings(const PipelineKey& key, const RayCastInputs& in) const {
  gpu::Bindings p;
  p.storage_image(shader::kBindingLut, lut_->view());
  p.buffer(shader::kBindingCounters, counters_->handle(), counters_->size());
  p.buffer(shader::kBindingEffects, effects_->handle(), effects_->size());
  p.buffer(shader::kBindingLut2D, lut2d_->handle(), lut2d_->size());
  p.buffer(shader::kBindingChannels, channels_->handle(), channels_->size());
  auto volume = [&](uint32_t k) { return in.volume[k < in.images ? k : 0]; };
  p.storage_image(shader::kBindingVolume, volume(0));
  // Images 1.. of a split volume; unused slots repeat image 0 (valid descriptors, never read).
  for (uint32_t k = 1; k < shader::kMaxVolumeImages; ++k) p.storage_image(shader::kBindingVolume1 + k - 1, volume(k));
  // Multi-resolution bindings; without a stand-in they repeat valid images and are never read.
  // The linear sampler only where the linear filter reads (a format without linear filtering
  // must not meet a linear sampler even in a binding the exact variant never reads).
  for (uint32_t k = 0; k < shader::kMaxVolumeImages; ++k)
    p.sampled_image(shader::kBindingVolumeSampled + k, volume(k), key.filter == Filter::Linear ? linear_sampler_ : sampler_,
                    render_detail::kVolumeImageLayout);
  p.storage_image(shader::kBindingCoarseVolume, in.stand_in ? in.stand_in : volume(0));
  p.storage_image(shader::kBindingLodMap, in.lod ? in.lod : in.maps->occupancy().view());
  // Block ESS reads the occupancy map, Chebyshev ESS the distance map; without skipping the
  // binding is unused but still valid.
  const gpu::Image& map = key.ess == EssMode::Block ? in.maps->occupancy() : in.maps->distance();
  p.storage_image(shader::kBindingOctantMap, in.maps->octants().view());
  p.storage_image(shader::kBindingColumnMap, in.maps->columns().view());
  p.storage_image(shader::kBindingCellMap, in.cells->image().view());
  p.storage_image(shader::kBindingSkipMap, map.view());
  p.storage_image(shader::kBindingChannelMasks, in.maps->channel_masks().view());
  p.storage_image(shader::kBindingOutput, output_->view());
  p.buffer(shader::kBindingTiles, tiles_->handle(), tiles_->size());
  // Without the copy: any valid image, never read (kSpecNeighbourTexels off).
  p.storage_image(shader::kBindingNeighbours, in.neighbours ? in.neighbours : volume(0));
  return p;
}

std::unique_ptr<gpu::ComputePipeline> RayCastPass::make_pipeline(const PipelineKey& key) const {
  const gpu::SpecializationValue spec[] = {
      {shader::kSpecCountSamples, key.count_samples ? 1u : 0u},
      {shader::kSpecEarlyRayTermination, key.early_ray_termination ? 1u : 0u},
      {shader::kSpecEmptySpaceSkipping, key.ess != EssMode::None ? 1u : 0u},
      {shader::kSpecVolumeImages, key.volume_images},
      {shader::kSpecMultiResolution, key.multires ? 1u : 0u},
      {shader::kSpecShading, key.shading ? 1u : 0u},
      {shader::kSpecGradientOpacity, key.gradient_opacity ? 1u : 0u},
      {shader::kSpecJitter, key.jitter ? 1u : 0u},
      {shader::kSpecTransfer2D, key.transfer_2d ? 1u : 0u},
      {shader::kSpecFilter, key.filter == Filter::Linear ? shader::kFilterLinear : shader::kFilterExact},
      {shader::kSpecAnisotropic, key.ess == EssMode::Anisotropic ? 1u : 0u},
      {shader::kSpecCellMap, key.cells ? 1u : 0u},
      {shader::kSpecCellMargin, std::bit_cast<uint32_t>(cell_margin_)},
      {shader::kSpecColumnRuns, key.column_runs ? 1u : 0u},
      {shader::kSpecBlend, uint32_t(key.blend)},
      {shader::kSpecChannels, key.channels},
      {shader::kSpecPackedChannels, key.packed_channels ? 1u : 0u},
      {shader::kSpecOpacityTable, key.opacity_table ? 1u : 0u},
      {shader::kSpecVisibleRuns, key.visible_runs ? 1u : 0u},
      {shader::kSpecNeighbourTexels, key.neighbour_texels ? 1u : 0u}};  // BlendMode's order is kBlendComposite's (static_assert below)
  // The build without effect code has no constants 5..7 (Vulkan ignores unknown ids).
  const std::span<const uint32_t> spirv = key.without_effect_code ? words(raycast_noeffects_spv) : words(raycast_spv);
  return std::make_unique<gpu::ComputePipeline>(context_, spirv, kRaycastBindings,
                                                uint32_t(sizeof(shader::RayCastParams)), spec);
}

void RayCastPass::prepare(const PipelineKey& key) {
  join_prepared();
  if (pipelines_.count(key)) return;
  prepared_key_ = key;
  // Compiling takes ~0.4 s on lavapipe; meanwhile the caller uploads. Only this thread touches
  // prepared_ until join_prepared(); a failure here is left for the frame to report.
  preparing_ = std::thread([this, key] {
    try {
      prepared_ = make_pipeline(key);
    } catch (...) {
      prepared_.reset();
    }
  });
}

void RayCastPass::join_prepared() {
  if (!preparing_.joinable()) return;
  preparing_.join();
  if (prepared_) pipelines_[prepared_key_] = std::move(prepared_);
}

const gpu::ComputePipeline& RayCastPass::pipeline(const PipelineKey& key) {
  join_prepared();
  auto& slot = pipelines_[key];
  if (!slot) slot = make_pipeline(key);
  return *slot;
}

void RayCastPass::ensure_output(unsigned width, unsigned height) {
  // The image only grows: a frame writes the pixels below its own size (the shader returns for
  // the rest) and the readback copies just them, so a viewer that alternates between reduced
  // and full resolution keeps one image instead of reallocating 2 x 16 bytes a pixel each time.
  if (output_ && output_->extent().width >= width && output_->extent().height >= height) return;
  if (output_) width = std::max(width, output_->extent().width), height = std::max(height, output_->extent().height);
  vkDeviceWaitIdle(context_.device());
  output_ = std::make_unique<gpu::Image>(
      context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R32G32B32A32_SFLOAT, VkExtent3D{width, height, 1},
      VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
  readback_ = std::make_unique<gpu::Buffer>(context_, VkDeviceSize(width) * height * 16,
                                            VK_BUFFER_USAGE_TRANSFER_DST_BIT, true);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    output_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_GENERAL);
  });
  // Tile culling's bookkeeping: a fresh image holds anything, so every tile may be non-zero.
  tiles_w_ = groups(width, shader::kRayCastLocalSizeX), tiles_h_ = groups(height, shader::kRayCastLocalSizeY);
  dirty_.assign(size_t(tiles_w_) * tiles_h_, 1);
  // Zeros for one band of 8 rows across the image: the source of the copies that zero tiles.
  zeros_ = std::make_unique<gpu::Buffer>(context_, VkDeviceSize(width) * shader::kRayCastLocalSizeY * 16,
                                         VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
  std::memset(zeros_->mapped(), 0, zeros_->size());
}

void RayCastPass::mark_written(unsigned width, unsigned height) {
  for (uint32_t ty = 0; ty < groups(height, shader::kRayCastLocalSizeY); ++ty)
    std::fill_n(dirty_.begin() + size_t(ty) * tiles_w_, groups(width, shader::kRayCastLocalSizeX), uint8_t(1));
}

uint32_t RayCastPass::list_tiles(const shader::RayCastParams& params, unsigned width, unsigned height) {
  width = width ? width : params.image_size.x, height = height ? height : params.image_size.y;
  zero_regions_.clear();
  TileCull cull = tile_culling_ && !culling_off_by_env_ ? cull_tiles(params, width, height) : TileCull{};
  // On lavapipe even a frame that culls nothing goes through the list, dealt to its threads
  // (deal_tiles): the grid's own order gives each thread one band of rows.
  const bool every_tile = cull.all;
  if (cull.all && dispatch_threads_ > 1) {
    cull.tiles_x = groups(width, shader::kRayCastLocalSizeX), cull.tiles_y = groups(height, shader::kRayCastLocalSizeY);
    cull.tiles = all_tiles(cull.tiles_x, cull.tiles_y);
    cull.all = false;
  }
  if (cull.all) {
    mark_written(width, height);
    return last_listed_ = kAllTiles;
  }
  const size_t n = cull.tiles.size();
  // The tiles left out must hold what a missing ray stores, (0, 0, 0, 0) in every mode
  // (raycast.comp's end: no sample, no channel maximum, no average; Iso and the effects act only
  // on hits). The output image keeps its texels between frames, and dirty_ says which tiles may
  // be non-zero (written by rays, or fresh): only those are zeroed, by copies from a buffer of
  // zeros (on lavapipe writing a pixel costs about what a missing ray does, and
  // vkCmdClearColorImage writes every pixel), one copy per run of such tiles along a row. A still
  // camera's frames after the first zero nothing; a moving one's the ring the box left.
  std::vector<uint8_t> listed(size_t(cull.tiles_x) * cull.tiles_y, 0);
  for (const uint32_t t : cull.tiles) listed[size_t(t >> 16) * cull.tiles_x + (t & 0xffff)] = 1;
  const uint32_t lx = shader::kRayCastLocalSizeX, ly = shader::kRayCastLocalSizeY;
  const VkExtent3D extent = output_->extent();
  for (uint32_t ty = 0; ty < cull.tiles_y; ++ty) {
    uint8_t* dirty = &dirty_[size_t(ty) * tiles_w_];
    for (uint32_t tx = 0; tx < cull.tiles_x;) {
      const bool zero = !listed[size_t(ty) * cull.tiles_x + tx] && dirty[tx];
      if (!zero) {
        dirty[tx] |= listed[size_t(ty) * cull.tiles_x + tx];
        ++tx;
        continue;
      }
      uint32_t end = tx;
      while (end < cull.tiles_x && !listed[size_t(ty) * cull.tiles_x + end] && dirty[end]) dirty[end++] = 0;
      // Whole tiles (to the image's edge, past the frame's if the image is larger), so that
      // dirty_ holds for every texel of a tile.
      VkBufferImageCopy region{};
      region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
      region.imageOffset = {int32_t(lx * tx), int32_t(ly * ty), 0};
      region.imageExtent = {std::min(lx * end, extent.width) - lx * tx, std::min(ly * (ty + 1), extent.height) - ly * ty, 1};
      zero_regions_.push_back(region);
      tx = end;
    }
  }
  const size_t padded = std::max<size_t>(1, groups(uint32_t(n), shader::kTileListRow)) * shader::kTileListRow;
  // Every frame of this pass waits for its submission (submit_and_wait), so no frame in flight
  // reads the list being rewritten.
  if (tiles_->size() < padded * sizeof(uint32_t)) {
    vkDeviceWaitIdle(context_.device());
    tiles_ = std::make_unique<gpu::Buffer>(context_, padded * sizeof(uint32_t), VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, true);
  }
  deal_tiles(cull.tiles, dispatch_threads_);
  auto* list = static_cast<uint32_t*>(tiles_->mapped());
  std::copy(cull.tiles.begin(), cull.tiles.end(), list);
  std::fill(list + n, list + padded, 0xffffffffu);  // past any image: those workgroups return
  last_listed_ = every_tile ? kAllTiles : uint32_t(n);
  return uint32_t(n);
}

void RayCastPass::set_dispatch_threads(unsigned threads) {
  dispatch_threads_ = threads ? threads : context_.dispatch_threads();
}

void RayCastPass::record(VkCommandBuffer cmd, const gpu::ComputePipeline& p, const PipelineKey& key,
                         const RayCastInputs& in, const shader::RayCastParams& params, unsigned width,
                         unsigned height, uint32_t listed, std::span<const VkBufferImageCopy> zero_regions) const {
  if (listed == kAllTiles) {
    p.record(cmd, bindings(key, in), &params);
    vkCmdDispatch(cmd, groups(width ? width : params.image_size.x, shader::kRayCastLocalSizeX),
                  groups(height ? height : params.image_size.y, shader::kRayCastLocalSizeY), 1);
    compute_barrier(cmd);
    return;
  }
  // Tile culling: the tiles left out hold only rays that miss the box; those that may be
  // non-zero are zeroed (list_tiles).
  if (!zero_regions.empty()) {
    vkCmdCopyBufferToImage(cmd, zeros_->handle(), output_->handle(), VK_IMAGE_LAYOUT_GENERAL, uint32_t(zero_regions.size()),
                           zero_regions.data());
    compute_barrier(cmd);
  }
  if (listed == 0) return;
  shader::RayCastParams listed_params = params;
  listed_params.flags |= shader::kFlagTileList;
  p.record(cmd, bindings(key, in), &listed_params);
  vkCmdDispatch(cmd, std::min(listed, shader::kTileListRow), groups(listed, shader::kTileListRow), 1);
  compute_barrier(cmd);
}

void RayCastPass::render(const PipelineKey& key, const RayCastInputs& in, const shader::RayCastParams& params,
                         ImageRGBA& image, unsigned tile_width, unsigned tile_height) {
  const unsigned width = tile_width ? tile_width : params.image_size.x;
  const unsigned height = tile_height ? tile_height : params.image_size.y;
  // A tile's workgroups must be the untiled image's (subgroups then hold the same pixels): its
  // origin on the 8x8 grid, and it ends on that grid or at the image's edge.
  if (params.tile_x % shader::kRayCastLocalSizeX || params.tile_y % shader::kRayCastLocalSizeY ||
      params.tile_x + width > params.image_size.x || params.tile_y + height > params.image_size.y ||
      ((params.tile_x + width) % shader::kRayCastLocalSizeX && params.tile_x + width != params.image_size.x) ||
      ((params.tile_y + height) % shader::kRayCastLocalSizeY && params.tile_y + height != params.image_size.y))
    throw Error("internal error: a tile off the ray caster's 8x8 grid");
  ensure_output(width, height);
  const auto& p = pipeline(key);
  const uint32_t listed = list_tiles(params, width, height);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    record(cmd, p, key, in, params, width, height, listed, zero_regions_);
    VkBufferImageCopy region{};
    region.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    region.imageExtent = {width, height, 1};
    output_->transition(cmd, VK_IMAGE_LAYOUT_GENERAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    vkCmdCopyImageToBuffer(cmd, output_->handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                           readback_->handle(), 1, &region);
    output_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_IMAGE_LAYOUT_GENERAL);
    compute_barrier(cmd);
  });
  image.width = width, image.height = height;
  image.pixels.resize(size_t(width) * height * 4);  // keeps its capacity between frames
  std::memcpy(image.pixels.data(), readback_->mapped(), image.pixels.size() * sizeof(float));
}

std::vector<double> RayCastPass::time(const PipelineKey& key, const RayCastInputs& in,
                                      const shader::RayCastParams& params, unsigned frames) {
  ensure_output(params.image_size.x, params.image_size.y);
  const auto& p = pipeline(key);
  const uint32_t listed = list_tiles(params);
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record(cmd, p, key, in, params, 0, 0, listed, zero_regions_); });  // warm-up
  gpu::TimestampPool timestamps(context_, 2 * frames);
  context_.submit_and_wait([&](VkCommandBuffer cmd) {
    timestamps.record_reset(cmd);
    for (unsigned f = 0; f < frames; ++f) {
      timestamps.record(cmd, 2 * f, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT);
      // After the warm-up the tiles left out are zero already: the frames trace the listed tiles.
      record(cmd, p, key, in, params, 0, 0, listed, {});
      timestamps.record(cmd, 2 * f + 1, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT);
    }
  });
  return timestamps.read_pair_durations_ms();
}

FrameCounters RayCastPass::count(const PipelineKey& key, const RayCastInputs& in, const shader::RayCastParams& params) {
  if (!key.count_samples) throw Error("internal error: counting with a variant that does not count");
  ensure_output(params.image_size.x, params.image_size.y);
  const auto& p = pipeline(key);
  std::memset(counters_->mapped(), 0, counters_->size());
  // Every ray of the frame, culled or not, so that the counts (rays among them) keep their meaning.
  context_.submit_and_wait([&](VkCommandBuffer cmd) { record(cmd, p, key, in, params, 0, 0, kAllTiles, {}); });
  mark_written(params.image_size.x, params.image_size.y);
  const auto* c = static_cast<const uint32_t*>(counters_->mapped());
  const auto wide = [&](uint32_t low) { return (uint64_t(c[low + 1]) << 32) | c[low]; };
  FrameCounters out;
  out.volume_samples = wide(shader::kCounterVolumeSamplesLow);
  out.map_samples = wide(shader::kCounterMapSamplesLow);
  out.skipped_samples = wide(shader::kCounterSkippedLow);
  out.rays = c[shader::kCounterRays];
  out.sample_steps = wide(shader::kCounterSampleStepsLow);
  out.map_steps = wide(shader::kCounterMapStepsLow);
  return out;
}

}  // namespace sparsecast
