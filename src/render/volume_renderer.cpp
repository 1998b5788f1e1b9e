#include "render/volume_renderer.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <string>

#include "core/vec.hpp"
#include "util/error.hpp"
#include "render/gpu_passes.hpp"

namespace sparsecast {

using render_detail::upload_3d;

VolumeRenderer::VolumeRenderer(gpu::Context& context) : context_(context), pass_(context) {
  maps_ = std::make_unique<SkipMaps>(context_, pass_.nearest_sampler(), options_.map_builder);
  cells_ = std::make_unique<CellMapImage>(context_);
}

namespace {
// Components of a packed channel image (packed_image_format: UNORM reads normalise per
// component exactly as the R format does).
uint32_t packed_components(uint32_t channels) { return channels == 2 ? 2 : 4; }  // 3: RGBA, the fourth 0
}  // namespace

VolumeRenderer::~VolumeRenderer() { vkDeviceWaitIdle(context_.device()); }

bool VolumeRenderer::filters_linearly(VoxelType type) const {
  VkFormatProperties props{};
  vkGetPhysicalDeviceFormatProperties(context_.physical_device(), volume_image_format(type), &props);
  return (props.optimalTilingFeatures & VK_FORMAT_FEATURE_SAMPLED_IMAGE_FILTER_LINEAR_BIT) != 0;
}

void VolumeRenderer::set_options(const RendererOptions& options) {
  if (options.map_builder != options_.map_builder) {
    if (maps_->ready()) throw Error("internal error: the map builder is chosen before a volume is uploaded");
    maps_ = std::make_unique<SkipMaps>(context_, pass_.nearest_sampler(), options.map_builder);
  }
  options_ = options;
  pass_.set_tile_culling(options.tile_culling);
  pass_.set_dispatch_threads(options.dispatch_threads);
}

// Drops the current volume, dense or sparse, and its maps (the next volume's grid may differ).
void VolumeRenderer::clear_volume() {
  vkDeviceWaitIdle(context_.device());
  volume_.reset();
  levels_.clear();
  neighbours_.reset();
  maps_->clear();
  cells_->clear();
  lod_image_.reset();
  lut_.clear();  // the next volume's set_lut gives its tables
}

void VolumeRenderer::upload_volume(const DenseVolume& input, const ValueMapping& mapping, unsigned block_size) {
  const DenseVolume* one[] = {&input};
  upload_channels(one, mapping, block_size);
}

void VolumeRenderer::upload_channels(std::span<const DenseVolume* const> inputs, const ValueMapping& mapping,
                                     unsigned block_size) {
  if (inputs.empty() || inputs.size() > shader::kMaxDrawnChannels)
    throw Error("at most " + std::to_string(shader::kMaxDrawnChannels) + " channels are drawn at once (" +
                std::to_string(inputs.size()) + " asked)");
  // NaN and +-Inf voxels follow the documented rule (replace_non_finite) here too, whoever the
  // caller is: a NaN texel would make NaN samples, and clamp(NaN) in the table lookup is
  // undefined in GLSL. A copy is made only of a channel that has something to replace.
  std::vector<std::optional<DenseVolume>> replaced(inputs.size());
  std::vector<const DenseVolume*> channels;
  for (size_t c = 0; c < inputs.size(); ++c) {
    const DenseVolume& in = *inputs[c];
    if (in.info.dims != inputs[0]->info.dims || in.info.type != inputs[0]->info.type)
      throw Error("internal error: the channels drawn differ in dimensions or type");
    if (in.info.type == VoxelType::Float32) {
      const float* f = reinterpret_cast<const float*>(in.data.data());
      if (!std::all_of(f, f + in.info.voxel_count(), [](float x) { return std::isfinite(x); })) {
        replaced[c] = in;
        replace_non_finite(*replaced[c]);
      }
    }
    channels.push_back(replaced[c] ? &*replaced[c] : &in);
  }
  const DenseVolume& volume = *channels[0];
  const auto& dims = volume.info.dims;
  const auto count = uint32_t(channels.size());
  const uint32_t limit = context_.properties().limits.maxImageDimension3D;
  // 2 to 4 channels: the components of one texel (one fetch per texel for all of them). More, or
  // with packing off: stacked along z (ChannelParams): channel c's slice z is image slice c d + z.
  bool packed = options_.pack_channels && count >= 2 && count <= 4;
  if (packed) {  // where the device can read the format as a storage image (lavapipe can)
    VkFormatProperties props{};
    vkGetPhysicalDeviceFormatProperties(context_.physical_device(),
                                        packed_image_format(volume.info.type, packed_components(count)), &props);
    packed = (props.optimalTilingFeatures & VK_FORMAT_FEATURE_STORAGE_IMAGE_BIT) != 0;
  }
  const uint32_t stacked = packed ? 1 : count;
  if (dims[0] > limit || dims[1] > limit || uint64_t(dims[2]) * stacked > limit)
    throw Error("volume " + format_dims(dims) + (count > 1 ? " x " + std::to_string(count) + " channels" : "") +
                " exceeds the device's 3D image limit of " + std::to_string(limit) +
                " per axis (brick files with sparse residency lift this)");
  clear_volume();
  info_ = volume.info;
  mapping_ = mapping;
  grid_ = make_block_grid(dims, block_size);
  channels_ = count;
  packed_channels_ = packed;
  if (packed) {
    upload_packed_channels(channels);
  } else {
    upload_stacked_channels(channels);
  }
  if (count == 1 && options_.neighbour_texels && NeighbourTexels::possible(context_, volume.info))
    neighbours_ = std::make_unique<NeighbourTexels>(context_, volume);
  shader::ChannelParams where{};
  for (uint32_t c = 0; c < count && !packed; ++c) where.slice_offset[c] = c * dims[2];
  pass_.set_channels(where);

  std::vector<uint32_t> ranges;
  for (const DenseVolume* channel : channels) {
    const std::vector<uint32_t> r = compute_block_ranges(*channel, grid_, mapping_);
    ranges.insert(ranges.end(), r.begin(), r.end());
  }
  maps_->reset(grid_, std::move(ranges));
  // Cell skipping needs B = 4 (125 bits per block), one channel and the caller's leave
  // (options): the map keeps a copy of the voxels.
  if (block_size == 4 && count == 1 && options_.cell_skipping) cells_->reset(volume, mapping_, grid_.map);
}


void VolumeRenderer::upload_packed_channels(const std::vector<const DenseVolume*>& channels) {
  const auto& dims = info_.dims;
  const auto count = uint32_t(channels.size());
  const uint32_t components = packed_components(count);
  const size_t size = voxel_size(info_.type), texel = size * components;
  volume_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, packed_image_format(info_.type, components),
                                         VkExtent3D{dims[0], dims[1], dims[2]}, render_detail::kVolumeImageUsage);
  const size_t slice_voxels = size_t(dims[0]) * dims[1];
  upload_3d(context_, *volume_, texel, [&](uint32_t z0, uint32_t slices, void* dst) {
    auto* out = static_cast<uint8_t*>(dst);
    std::memset(out, 0, size_t(slices) * slice_voxels * texel);
    for (uint32_t c = 0; c < count; ++c) {
      const uint8_t* src = channels[c]->data.data() + size_t(z0) * slice_voxels * size;
      for (size_t i = 0; i < size_t(slices) * slice_voxels; ++i) {
        uint8_t* o = out + i * texel + c * size;
        std::memcpy(o, src + i * size, size);
        if (info_.type == VoxelType::Int16) o[1] ^= 0x80;  // biased by +32768 in UNORM (texel_value)
      }
    }
  }, render_detail::kVolumeImageLayout);
}

void VolumeRenderer::upload_stacked_channels(const std::vector<const DenseVolume*>& channels) {
  const auto& dims = info_.dims;
  const auto count = uint32_t(channels.size());
  const DenseVolume& volume = *channels[0];
  volume_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, volume_image_format(volume.info.type),
                                         VkExtent3D{dims[0], dims[1], dims[2] * count},
                                         render_detail::kVolumeImageUsage);
  const size_t texel = voxel_size(volume.info.type);
  const size_t slice_bytes = size_t(dims[0]) * dims[1] * texel;
  upload_3d(context_, *volume_, texel, [&](uint32_t z0, uint32_t slices, void* dst) {
    for (uint32_t k = 0; k < slices; ++k) {
      const uint32_t z = z0 + k;
      const uint8_t* src = channels[z / dims[2]]->data.data() + size_t(z % dims[2]) * slice_bytes;
      auto* out = static_cast<uint8_t*>(dst) + size_t(k) * slice_bytes;
      if (volume.info.type == VoxelType::Int16) {
        // Stored biased by +32768 in R16_UNORM (see texel_value): flipping the sign bit does it.
        auto* d16 = reinterpret_cast<uint16_t*>(out);
        const auto* s16 = reinterpret_cast<const uint16_t*>(src);
        for (size_t i = 0; i < slice_bytes / 2; ++i) d16[i] = uint16_t(s16[i] ^ 0x8000u);
      } else {
        std::memcpy(out, src, slice_bytes);
      }
    }
  }, render_detail::kVolumeImageLayout);
}

void VolumeRenderer::set_sparse_levels(const SparseLevels& sparse) {
  if (sparse.levels.empty() || sparse.levels.size() > 2)
    throw Error("internal error: a sparse volume is drawn from one level and at most one stand-in");
  if (sparse.channels == 0 || sparse.channels > shader::kMaxDrawnChannels || (sparse.channels > 1 && sparse.levels.size() > 1))
    throw Error("internal error: several streamed channels are drawn from one level, at most " +
                std::to_string(shader::kMaxDrawnChannels));
  clear_volume();
  channels_ = sparse.channels;
  packed_channels_ = false;
  info_ = sparse.info;
  mapping_ = sparse.mapping;
  grid_ = make_block_grid(info_.dims, sparse.block_size);
  sparse_apron_ = sparse.apron;
  const UploadPath path = UploadPath::probe(context_, info_.type, options_.direct_upload);
  for (const SparseLevels::Level& lv : sparse.levels) {
    if (!levels_.empty() && lv.level <= levels_.back()->level())
      throw Error("internal error: the coarse stand-in must be a coarser level of the file");
    levels_.push_back(
        std::make_unique<ResidentLevel>(context_, info_.type, lv.level, lv.bricks, lv.split, path, channels_));
  }
  if (levels_[0]->bricks().dims != info_.dims) throw Error("internal error: the level drawn has other dimensions");
  // Stacked channels: drawn channel k from slice k * stacked_depth() (whole bricks), which the
  // shader's per-channel clamp makes the same samples as the dense stack's k * depth.
  shader::ChannelParams where{};
  for (uint32_t k = 0; k < channels_; ++k) where.slice_offset[k] = k * levels_[0]->stacked_depth();
  pass_.set_channels(where);
}

void VolumeRenderer::set_block_ranges(std::vector<uint32_t> ranges, const std::vector<uint8_t>& lod) {
  if (levels_.empty()) throw Error("internal error: block ranges are given for sparse volumes");
  if (ranges.size() != grid_.block_count() * channels_ || (multires() && lod.size() != grid_.block_count()))
    throw Error("internal error: block ranges of the wrong size");
  if (multires()) {
    const VkExtent3D map_extent{grid_.map[0], grid_.map[1], grid_.map[2]};
    if (!lod_image_)
      lod_image_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_3D, VK_FORMAT_R8_UINT, map_extent,
                                                VK_IMAGE_USAGE_STORAGE_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT);
    const size_t map_slice = size_t(grid_.map[0]) * grid_.map[1];
    upload_3d(context_, *lod_image_, 1, [&](uint32_t z0, uint32_t count, void* dst) {
      std::memcpy(dst, lod.data() + z0 * map_slice, count * map_slice);
    }, VK_IMAGE_LAYOUT_GENERAL);
  }
  if (maps_->ready())  // maps exist: refresh the block ranges they are built from
    maps_->update_ranges(std::move(ranges));
  else
    maps_->reset(grid_, std::move(ranges));
}

MapBuildTimes VolumeRenderer::set_lut(const std::vector<float>& lut) {
  const size_t table = 4 * size_t(shader::kLutSize);
  if (lut.size() != table * channels_) throw Error("transfer-function table has the wrong size");
  if (!volume_ && levels_.empty()) throw Error("no volume uploaded");
  vkDeviceWaitIdle(context_.device());
  pass_.set_lut(lut);
  lut_ = lut;
  table_step_ = 0.0;  // the table as given is on the device
  std::vector<uint32_t> prefixes;
  for (uint32_t c = 0; c < channels_; ++c) {
    const std::vector<uint32_t> prefix =
        skip_prefix(std::vector<float>(lut.begin() + c * table, lut.begin() + (c + 1) * table), options_.skip);
    prefixes.insert(prefixes.end(), prefix.begin(), prefix.end());
  }
  // Also while there is no map: a later volume starts from the current table (one channel's).
  if (channels_ == 1) cells_->set_table(prefixes);
  return maps_->build(prefixes);
}

// Keyed by every specialisation constant, the volume's (split images, stand-in) included: a new
// volume or table reuses the pipelines it finds (resources are given at record time).
PipelineKey VolumeRenderer::pipeline_key(bool count_samples, const RenderSettings& s, uint32_t images,
                                         bool multires, bool dense) const {
  const Effects& e = s.effects;
  // Cells only for a single-level volume (may_use_cells), whatever the volume held now.
  const bool cells = !multires && uses_cells(s);
  // Visible runs (kSpecVisibleRuns) take samples in blocks the map was not asked about: only
  // where every texel is resident. Composite only, one channel, no cells; every table. Through
  // semi-transparent matter rays run long (the dense head: 0.93x the frame); behind opaque
  // surfaces they end a few samples in, and since the ray loop became a step (raycast.comp
  // marchStep) the runs no longer cost there (docs/benchmarks.md, session 28).
  const bool visible_runs = dense && !multires && !cells && channels_ == 1 && s.ess != EssMode::None &&
                            s.blend == BlendMode::Composite;
  return {count_samples, s.early_ray_termination, s.ess, e.shading, e.gradient_opacity, e.jitter, e.transfer_2d,
          options_.without_effect_code, images, multires, s.filter, cells,
          s.ess == EssMode::Anisotropic && column_runs_, s.blend, channels_, packed_channels_, s.opacity_table,
          visible_runs, dense && neighbours_ && s.filter == Filter::Exact};
}

void VolumeRenderer::prepare_pipeline(const RenderSettings& s, uint32_t images, bool multires) {
  pass_.prepare(pipeline_key(false, s, images, multires, false));  // a sparse volume's
}

// The table on the device for the frame: lut_ as it is, or (opacity_table) its opacities
// corrected for the view's nominal step s0, 1 - (1 - a)^s0 in double; an entry > 0 stays > 0 (the
// maps, built from lut_, skip exactly where the corrected table is transparent). s0 is the
// central ray's step without Eqn 2's rounding up: 1 / (f max(d) |v / d|) for its unit direction v.
void VolumeRenderer::sync_opacity_table(const ViewRays& rays, const RenderSettings& s) {
  if (lut_.empty()) return;
  double step = 0.0;
  if (s.opacity_table) {
    const Vec3 v = normalize(rays.forward);
    const Dims& d = info_.dims;
    const Vec3 per_dim{v.x / double(d[0]), v.y / double(d[1]), v.z / double(d[2])};
    step = 1.0 / (s.sampling * double(std::max({d[0], d[1], d[2]})) * length(per_dim));
    if (!std::isfinite(step) || !(step > 0.0)) throw Error("--opacity-correction table: the view has no step length");
  }
  if (step == table_step_) return;
  vkDeviceWaitIdle(context_.device());
  if (step == 0.0) {
    pass_.set_lut(lut_);
  } else {
    std::vector<float> table = lut_;
    for (size_t k = 3; k < table.size(); k += 4) {
      const double a = std::clamp(double(lut_[k]), 0.0, 1.0);
      const float corrected = float(1.0 - std::pow(1.0 - a, step));
      table[k] = a > 0.0 ? std::max(corrected, std::numeric_limits<float>::min()) : 0.0f;
    }
    pass_.set_lut(table);
  }
  table_step_ = step;
}

void VolumeRenderer::prepare_skipping(const ViewRays& rays, const RenderSettings& s) {
  // A frame of a blend mode whose samples skip by another rule (MinIp: opaque, not transparent)
  // rebuilds the maps from the table by its rule first. (A streamed volume's residency follows
  // the rule its stream was started with: VolumeStream reads options().skip.)
  if (skip_rule(s, mapping_) != options_.skip && !lut_.empty()) {
    options_.skip = skip_rule(s, mapping_);
    set_lut(std::vector<float>(lut_));
  }
  sync_opacity_table(rays, s);
  const uint8_t octants = view_octants(rays);
  const int axis = column_axis(rays);
  // The view picks the variant (kSpecColumnRuns): a branch on a push constant instead left the
  // perspective views 2-3 % slower with the runs unread.
  column_runs_ = column_runs_pay(rays, axis);
  if (s.ess == EssMode::Anisotropic && maps_->ready() && !maps_->octants_ready(octants, axis)) {
    vkDeviceWaitIdle(context_.device());
    maps_->build_octants(octants, axis);
  }
  if (may_use_cells(s) && !cells_->ready() && cells_->has_table()) {
    vkDeviceWaitIdle(context_.device());
    cells_->build();
  }
}

shader::RayCastParams VolumeRenderer::params_for(const ViewRays& rays, const RenderSettings& s) {
  const bool sparse = !levels_.empty();
  if (!volume_ && !sparse) throw Error("no volume uploaded");
  if (sparse && s.ess == EssMode::None)
    throw Error("a sparse volume renders with --ess block, chebyshev or anisotropic: without a skip map, rays would read "
                "pages that are not bound");
  if (sparse && s.effects.apron_voxels() > sparse_apron_)
    throw Error("internal error: the sparse volume was uploaded for an apron of " + std::to_string(sparse_apron_) +
                " voxel(s), but the effects read " + std::to_string(s.effects.apron_voxels()));
  if (options_.without_effect_code && s.effects.any()) throw Error("internal error: effects asked of the build without them");
  if (s.blend == BlendMode::Iso && channels_ > 1)
    throw Error("--blend iso draws one channel's surface: choose the channel with --channels");
  if (s.blend == BlendMode::Iso && !s.effects.shading)
    throw Error("internal error: --blend iso is drawn shaded (settings.effects.shading)");
  if (channels_ > 1 && (s.effects.needs_gradient() || s.effects.transfer_2d))
    throw Error("shading, gradient opacity and 2D transfer functions draw one channel; choose one with --channels");
  if (s.opacity_table && channels_ > 1)
    throw Error("--opacity-correction table draws one channel (several are corrected per sample)");
  if (channels_ > 1 && s.filter == Filter::Linear)
    throw Error("several channels are drawn with --filter exact (the linear filter would blend channels at their "
                "first and last slices)");
  if (s.filter == Filter::Linear && !filters_linearly(info_.type))
    throw Error("the Vulkan device '" + context_.device_name() + "' cannot filter " +
                std::string(voxel_type_name(info_.type)) + " images linearly: use --filter exact");
  shader::RayCastParams p = make_raycast_params(info_, rays, mapping_, s, grid_.block);
  p.slab_depth = sparse ? levels_[0]->split().slab_depth : 0u;
  p.column_axis = uint32_t(maps_->octant_column_axis());  // the axis the octant planes' runs were built along
  pass_.set_effects(rays, mapping_, s);
  if (multires()) {
    const Dims& cd = levels_[1]->bricks().dims;
    p.coarse_dims = {float(cd[0]), float(cd[1]), float(cd[2])};
    // Coarse texel per fine texel of the stand-in: 2^-(levels between them), exact in float.
    p.coarse_scale = float(1.0 / double(1u << (levels_[1]->level() - levels_[0]->level())));
  }
  return p;
}

RayCastInputs VolumeRenderer::inputs() const {
  RayCastInputs in;
  if (levels_.empty()) {
    in.volume[0] = volume_->view();
    if (neighbours_) in.neighbours = neighbours_->view();
  } else {
    in.images = levels_[0]->images();
    for (uint32_t k = 0; k < in.images; ++k) in.volume[k] = levels_[0]->view(k);
    if (multires()) in.stand_in = levels_[1]->view(0);
  }
  if (lod_image_) in.lod = lod_image_->view();
  in.maps = maps_.get();
  in.cells = cells_.get();
  return in;
}

ImageRGBA VolumeRenderer::render(const ViewRays& rays, const RenderSettings& s) {
  ImageRGBA image;
  render(rays, s, image);
  return image;
}

void VolumeRenderer::render(const ViewRays& rays, const RenderSettings& s, ImageRGBA& image) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  last_variant_ = pipeline_key(false, s, volume_images(), multires(), levels_.empty());
  pass_.render(last_variant_, inputs(), params, image);
}

void VolumeRenderer::render_tile(const ViewRays& rays, const RenderSettings& s, unsigned x, unsigned y,
                                 unsigned width, unsigned height, ImageRGBA& image) {
  prepare_skipping(rays, s);
  auto params = params_for(rays, s);
  params.tile_x = x, params.tile_y = y;
  last_variant_ = pipeline_key(false, s, volume_images(), multires(), levels_.empty());
  pass_.render(last_variant_, inputs(), params, image, width, height);
}

std::vector<double> VolumeRenderer::time_frames(const ViewRays& rays, const RenderSettings& s, unsigned frames) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  last_variant_ = pipeline_key(false, s, volume_images(), multires(), levels_.empty());
  return pass_.time(last_variant_, inputs(), params, frames);
}

FrameCounters VolumeRenderer::count(const ViewRays& rays, const RenderSettings& s) {
  prepare_skipping(rays, s);
  const auto params = params_for(rays, s);
  last_variant_ = pipeline_key(true, s, volume_images(), multires(), levels_.empty());
  return pass_.count(last_variant_, inputs(), params);
}

}  // namespace sparsecast
