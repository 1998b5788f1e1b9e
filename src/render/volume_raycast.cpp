#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <iterator>

#include "util/error.hpp"
#include "gpu/timestamp_pool.hpp"
#include "raycast_noeffects_spv.h"
#include "raycast_spv.h"
#include "render/gpu_passes.hpp"
#include "render/volume_renderer.hpp"

// The ray-cast pass of VolumeRenderer: its parameters, bindings, pipelines (one per set of
// specialisation constants, built ahead on a worker) and frames (render, time, count). The
// volume's upload and maps are volume_renderer.cpp, the sparse path volume_residency.cpp.
namespace sparsecast {
namespace {

using render_detail::compute_barrier;
using render_detail::groups;
using render_detail::words;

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
    VK_DESCRIPTOR_TYPE_STORAGE_IMAGE,           // kBindingColumnMap (R8_UINT, stacked as the octant map)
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
              std::size(kRaycastBindings) == shader::kBindingColumnMap + 1);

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
std::span<const VkDescriptorType> VolumeRenderer::raycast_binding_types() { return kRaycastBindings; }

uint32_t VolumeRenderer::raycast_storage_images() {
  return uint32_t(std::count(std::begin(kRaycastBindings), std::end(kRaycastBindings), VK_DESCRIPTOR_TYPE_STORAGE_IMAGE));
}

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
  p.storage_image(shader::kBindingColumnMap, maps_->columns().view());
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
          without_effect_code_, images, multires, s.filter, uses_cells(s, multires),
          s.ess == EssMode::Anisotropic && column_runs_};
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
      {shader::kSpecCellMargin, std::bit_cast<uint32_t>(cell_margin_)},
      {shader::kSpecColumnRuns, s.ess == EssMode::Anisotropic && column_runs_ ? 1u : 0u}};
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
  const int axis = column_axis(rays);
  // The view picks the variant (kSpecColumnRuns): a branch on a push constant instead left the
  // perspective views 2-3 % slower with the runs unread.
  column_runs_ = column_runs_pay(rays, axis);
  if (s.ess == EssMode::Anisotropic && maps_->ready() && !maps_->octants_ready(octants, axis)) {
    vkDeviceWaitIdle(context_.device());
    octant_ms_ = maps_->build_octants(octants, axis);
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
  p.column_axis = uint32_t(maps_->octant_column_axis());  // the axis the octant planes' runs were built along
  if (s.effects.any()) *static_cast<shader::EffectParams*>(effects_->mapped()) = make_effect_params(rays, mapping_, s.effects);
  if (s.effects.transfer_2d) {
    const std::vector<float> lut2d = build_transfer_2d_lut(s.effects, mapping_, shader::kLutSize);
    std::memcpy(lut2d_->mapped(), lut2d.data(), lut2d.size() * sizeof(float));
  }
  if (coarse_image_) {
    const Dims& cd = coarse_.bricks.dims;
    p.coarse_dims = {float(cd[0]), float(cd[1]), float(cd[2])};
    p.coarse_scale = float(coarse_scale());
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
  out.sample_steps = wide(shader::kCounterSampleStepsLow);
  out.map_steps = wide(shader::kCounterMapStepsLow);
  return out;
}

}  // namespace sparsecast
