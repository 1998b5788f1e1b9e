#include "scene/scene.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <limits>

#include "core/default_tf.hpp"
#include "maps/block_grid.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "io/input.hpp"
#include "convert/zarr_index.hpp"
#include "scene/overlays.hpp"
#include "shared_types.h"
#include "stream/sparse_volume.hpp"

namespace sparsecast {

Camera build_camera(const CameraDesc& c, const VolumeInfo& info, const RenderSettings& s) {
  const Vec3 extent = info.extent();
  if (c.view) {
    if (c.eye || c.at || c.up) throw Error("--view cannot be combined with --eye/--at/--up");
    return axis_view(*c.view, extent, s.width, s.height);
  }
  Camera cam = default_view(extent);
  if (c.eye) cam.eye = *c.eye;
  if (c.at) cam.at = *c.at;
  if (c.up) {
    cam.up = *c.up;
  } else if (length(cam.at - cam.eye) > 0 && length(cross(normalize(cam.at - cam.eye), cam.up)) < 1e-3) {
    cam.up = {0, 0, 1};  // the default up happens to be parallel to the chosen view direction
  }
  cam.fov_deg = c.fov.value_or(30.0);
  cam.ortho = c.ortho.value_or(false);
  if (cam.ortho) cam.ortho_height = c.ortho_height.value_or(length(extent));
  return cam;
}

namespace {

// A volume of several channels (a brick file's, or an input read whole): the channels drawn
// (`display`: the file's word on each, `range_of`: each one's finite range) and, densely, their
// voxels (`read`). A brick file's drawn channels are streamed (issue 28: residency per channel,
// stream/stream_plan.hpp) under --residency sparse, or under auto when they do not fit the dense
// limit (--budget, else half the memory); otherwise held in memory as before.
void load_channels(Scene& scene, const SceneDesc& d, const std::vector<ChannelDisplay>& display,
                   const std::function<std::pair<double, double>(uint32_t)>& range_of,
                   const std::function<DenseVolume(uint32_t)>& read, size_t& replaced, ResidencyMode residency) {
  scene.channels = resolve_channels(d.channels, display, range_of, d.tf, shader::kMaxDrawnChannels);
  if (scene.settings.blend == BlendMode::Iso && scene.channels.size() > 1)
    throw Error("--blend iso draws one channel's surface: choose the channel with --channels");
  if (scene.settings.effects.needs_gradient() && scene.channels.size() > 1)
    throw Error("shading, gradient opacity and 2D transfer functions draw one channel: choose it with --channels");
  const uint64_t drawn_bytes = scene.info.byte_size() * scene.channels.size();
  scene.sparse = scene.reader && (scene.sparse_required || (residency == ResidencyMode::Auto && scene.sparse &&
                                                            drawn_bytes > (scene.budget_bytes ? scene.budget_bytes
                                                                                              : default_dense_limit())));
  scene.volume = {};
  // Several channels are fluorescence-like data: drawn as a maximum-intensity projection unless
  // a blend mode is asked for (napari's default for images too).
  if (!d.blend) scene.settings.blend = BlendMode::Mip;
  if (scene.sparse) {  // streamed: nothing read here; the table covers every drawn channel's range
    if (!d.volume.range) {
      scene.lo = std::numeric_limits<double>::infinity(), scene.hi = -scene.lo;
      for (const DrawnChannel& c : scene.channels) {
        const auto [lo, hi] = range_of(c.index);
        scene.lo = std::min(scene.lo, lo), scene.hi = std::max(scene.hi, hi);
      }
    }
    return;
  }
  for (const DrawnChannel& c : scene.channels) {
    DenseVolume v = read(c.index);
    v.info.spacing = scene.info.spacing;
    replaced += replace_non_finite(v);
    scene.channel_volumes.push_back(std::move(v));
  }
  if (!d.volume.range) {  // the table covers every drawn channel's values
    scene.lo = std::numeric_limits<double>::infinity(), scene.hi = -scene.lo;
    for (const DenseVolume& v : scene.channel_volumes) {
      const auto [lo, hi] = value_range(v);
      scene.lo = std::min(scene.lo, lo), scene.hi = std::max(scene.hi, hi);
    }
  }
}

// Any input but a brick file (raw, NRRD, TIFF, NIfTI, Zarr, OpenVDB: io/input.hpp), read whole,
// every channel, within --budget (else half the memory); several channels as a brick file's.
void load_dense(Scene& scene, const SceneDesc& d, const RawReadOptions& raw, size_t& replaced) {
  DenseInput in = load_dense_input(d.volume.path, raw, scene.budget_bytes ? scene.budget_bytes : default_dense_limit(),
                                   scene.budget_bytes ? "--budget" : "half this machine's memory");
  scene.info = in.channels[0].info;
  scene.info.spacing = d.volume.spacing.value_or(scene.info.spacing);
  scene.unit = spacing_unit_of(in.metadata);
  if (in.channels.size() == 1) {
    scene.volume = std::move(in.channels[0]);
    scene.volume.info.spacing = scene.info.spacing;
    replaced = replace_non_finite(scene.volume);
    return;
  }
  // Each channel's finite range, (0, 0) where it has none: the brick file's channel_range.
  std::vector<std::pair<double, double>> ranges;
  for (const DenseVolume& v : in.channels) {
    const auto r = value_range(v);
    ranges.push_back(std::isfinite(r.first) ? r : std::pair{0.0, 0.0});
  }
  load_channels(scene, d, in.display, [&](uint32_t c) { return ranges.at(c); },
                [&](uint32_t c) { return std::move(in.channels.at(c)); }, replaced, ResidencyMode::Dense);
}

// The brick file a scene reads: a .scv, or the in-place index of an OME-Zarr group or Zarr array
// (convert/zarr_index.hpp, used or built first) under --residency sparse, or under auto when it
// does not fit the dense limit (an input that fits is read whole, as before); "" for the others.
std::string brick_file_of(const std::string& path, ResidencyMode residency, uint64_t budget,
                          const std::function<void()>& beside_index_build) {
  if (ScvReader::is_scv(path)) return path;
  if (residency == ResidencyMode::Dense || !is_zarr_path(path)) return "";
  if (residency == ResidencyMode::Auto) {
    const auto source = open_slab_source(path, {});
    if (source->info().byte_size() * source->channel_count() <= (budget ? budget : default_dense_limit())) return "";
  }
  return ensure_zarr_index(path, beside_index_build);
}

}  // namespace

uint32_t histogram_level(const ScvReader& reader) {
  // Its finest level of at most kDefaultTfSamples voxels (level 0 when the volume is that small,
  // so a small file counts what its raw counts), never the whole of a large file.
  const auto& levels = reader.levels();
  for (uint32_t l = 0; l < levels.size(); ++l)
    if (uint64_t(levels[l].dims[0]) * levels[l].dims[1] * levels[l].dims[2] <= kDefaultTfSamples) return l;
  return uint32_t(levels.size() - 1);
}

ValueHistogram scene_histogram(const Scene& scene) {
  if (!scene.reader) return value_histogram(scene.volume, scene.lo, scene.hi);
  // A brick file: the level histogram_level picks, whether the file is read dense or sparse.
  return value_histogram(scene.reader->read_level(histogram_level(*scene.reader)), scene.lo, scene.hi);
}

namespace {

// `memory`: a volume in memory (load_scene_from_memory) instead of d.volume.path.
Scene load_scene_from(const SceneDesc& d, const std::vector<std::string>& outputs, DenseVolume* memory,
                      const std::function<void()>& beside_index_build = {}) {
  validate(d);
  if (d.volume.path.empty() && !memory) throw Error("no volume: give INPUT, or --scene with volume.path");
  Scene scene;
  scene.desc = d;
  scene.input = d.volume.path;
  RenderSettings& settings = scene.settings;
  settings.width = d.width.value_or(512);
  settings.height = d.height.value_or(512);
  settings.sampling = d.quality.sampling.value_or(1.0);
  settings.ert_threshold = d.quality.ert_threshold.value_or(0.99);
  settings.early_ray_termination = d.quality.ert.value_or(true);
  settings.opacity_table = d.quality.opacity_table.value_or(false);
  settings.blend = BlendMode::Composite;
  scene.ess = d.quality.ess.value_or(AutoOr<EssMode>{});
  scene.filter = d.quality.filter.value_or(AutoOr<Filter>{});
  scene.cells = d.quality.cells.value_or(CellSkipping::Auto);
  // Until resolve_choices: the fixed choices, or placeholders that nothing renders with.
  settings.ess = scene.ess.fixed.value_or(EssMode::Chebyshev);
  settings.filter = scene.filter.fixed.value_or(Filter::Exact);
  settings.effects = effective_effects(d);
  // The isosurface is drawn shaded (set_blend): the scene's material and lights, or the defaults.
  if (d.blend) set_blend(settings, *d.blend);
  settings.clip = clip_of(d.clip);
  validate(settings);
  scene.block = d.quality.block;
  if (scene.block) make_block_grid({1, 1, 1}, *scene.block);  // validates the block size
  scene.device = d.device.value_or(gpu::DevicePreference::Auto);
  // What each output gets (temporary + rename, or streamed), before any work; never an input.
  check_outputs(outputs, {.inputs = {d.volume.path, d.file}});
  RawReadOptions raw;
  if (d.volume.dims) raw.dims = *d.volume.dims;
  if (d.volume.type) raw.type = *d.volume.type;
  if (d.volume.spacing) raw.spacing = *d.volume.spacing;
  const ResidencyMode residency = d.residency.mode.value_or(ResidencyMode::Auto);
  scene.budget_bytes = d.residency.budget_bytes.value_or(0);
  scene.max_image_bytes = d.residency.max_image_bytes.value_or(0);

  size_t replaced = 0;
  if (memory) {
    if (d.volume.dims || d.volume.type) throw Error("dims and type describe raw files, not a volume in memory");
    scene.volume = std::move(*memory);
    if (d.volume.spacing) scene.volume.info.spacing = *d.volume.spacing;
    replaced = replace_non_finite(scene.volume);
    scene.info = scene.volume.info;
  } else if (const std::string brick_file = brick_file_of(d.volume.path, residency, scene.budget_bytes, beside_index_build);
             !brick_file.empty()) {
    if (d.volume.dims || d.volume.type) throw Error("--dims and --type apply to raw input only");
    scene.reader = std::make_shared<ScvReader>(brick_file);
    const auto& h = scene.reader->header();
    scene.info.dims = h.dims;
    scene.info.type = h.type;
    scene.info.spacing = d.volume.spacing.value_or(h.spacing);
    scene.unit = spacing_unit_of_scv(scene.reader->metadata());
    // auto: sparse when skipping is on (without a skip map every voxel is read); SceneRenderer
    // falls back to dense, saying so, on a device without sparse residency.
    scene.sparse = residency == ResidencyMode::Sparse ||
                   (residency == ResidencyMode::Auto && scene.ess.fixed != EssMode::None);
    scene.sparse_required = residency == ResidencyMode::Sparse;
    if (scene.reader->channel_count() > 1) {
      const ScvReader& reader = *scene.reader;
      load_channels(scene, d, reader.channels(), [&](uint32_t c) { return reader.channel_range(c); },
                    [&](uint32_t c) { return reader.read_level(0, c); }, replaced, residency);
    } else if (scene.sparse && scene.budget_bytes) {  // before the device starts: a budget too small for the maps
      // The smallest maps: a chosen block size, or 16 (what plan_stream falls back to).
      const unsigned block = scene.block.value_or(16);
      const uint64_t overhead = sparse_overhead_bytes(h.dims, block, false, h.dims, block, 4,
                                                               scene.ess.fixed == EssMode::Anisotropic);
      if (scene.budget_bytes <= overhead)
        throw Error("--budget " + std::to_string(scene.budget_bytes >> 10) + " KiB does not even hold the occupancy and "
                    "distance maps and block ranges (" + std::to_string(overhead >> 10) + " KiB at --block " +
                    std::to_string(block) + (block < 16 ? "; a larger --block makes them smaller)" : ")"));
    }
    if (!scene.sparse && scene.channels.empty()) {
      scene.volume = scene.reader->read_level(0);
      scene.volume.info.spacing = scene.info.spacing;
      replaced = replace_non_finite(scene.volume);
    }
  } else {
    if (residency == ResidencyMode::Sparse) require_brick_file(d.volume.path, "--residency sparse");
    load_dense(scene, d, raw, replaced);
  }
  // A spacing given here is in a unit the file does not know; the scene's overlays.unit says it.
  if (d.volume.spacing) scene.unit = LengthUnit::Unknown;
  if (d.overlays.unit) scene.unit = *d.overlays.unit;
  // The volume's world extent (voxels x spacing) places the default camera and bounds every ray;
  // a spacing that makes it overflow (1e308) failed later with a camera message.
  const Vec3 extent = scene.info.extent();
  if (!(extent.x <= 1e11 && extent.y <= 1e11 && extent.z <= 1e11))
    throw Error("the volume's extent (dimensions x spacing " + format_dims(scene.info.dims) + " x (" +
                std::to_string(scene.info.spacing.x) + ", " + std::to_string(scene.info.spacing.y) + ", " +
                std::to_string(scene.info.spacing.z) + ")) is larger than 1e11 world units");
  if (replaced) std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", replaced);
  if (d.volume.range) {
    std::tie(scene.lo, scene.hi) = *d.volume.range;
  } else if (!scene.channels.empty()) {
    // load_channels: the range over every drawn channel
  } else if (scene.sparse) {
    scene.lo = scene.reader->header().value_min;  // finite min/max of the file
    scene.hi = scene.reader->header().value_max;
  } else {
    std::tie(scene.lo, scene.hi) = value_range(scene.volume);
  }
  // No table asked for: the histogram rule (core/default_tf.hpp), the same for every command
  // (several channels: each channel's table comes from its window, resolve_channels).
  if (d.tf) {
    scene.tf = *d.tf;
  } else if (!scene.channels.empty()) {
    scene.tf = plain_ramp(scene.lo, scene.hi);
  } else {
    scene.histogram = scene_histogram(scene);
    scene.tf = default_transfer_function(*scene.histogram);
  }
  if (scene.channels.empty() && !d.channels.empty()) {
    // One channel: a look given for channel 0 (a colour, window or gamma) makes its table.
    const std::vector<DrawnChannel> one = resolve_channels(
        d.channels, {ChannelDisplay{}}, [&](uint32_t) { return std::pair{scene.lo, scene.hi}; }, d.tf, 1);
    scene.tf = one[0].tf;
  }
  scene.camera = build_camera(d.camera, scene.info, settings);
  scene.rays = make_view_rays(scene.camera, scene.info.spacing, settings.width, settings.height);
  scene.mapping = make_value_mapping(scene.info.type, scene.lo, scene.hi, shader::kLutSize);
  if (scene.sparse && scene.ess.fixed == EssMode::None)
    throw Error("--ess none reads every voxel, which a sparse volume does not have: use --ess block, chebyshev or "
                "anisotropic, or --residency dense");
  build_tables(scene);
  if (settings.effects.transfer_2d) {
    // The 2D function replaces the 1D one; its envelope (the rows' maximum) is the 1D table that
    // decides visibility: occupancy, needed bricks and the shader's first test.
    if (d.tf) throw Error("a 2D transfer function replaces --tf / transfer_function: give one of them");
    scene.lut = transfer_2d_envelope(build_transfer_2d_lut(settings.effects, scene.mapping, shader::kLutSize),
                                     settings.effects.transfer_2d_rows.size(), shader::kLutSize);
  }
  return scene;
}

}  // namespace

Scene load_scene(const SceneDesc& d, const std::vector<std::string>& outputs,
                 const std::function<void()>& beside_index_build) {
  return load_scene_from(d, outputs, nullptr, beside_index_build);
}

Scene load_scene_from_memory(const SceneDesc& d, DenseVolume volume) { return load_scene_from(d, {}, &volume); }

void build_tables(Scene& scene) {
  if (scene.channels.empty()) {
    scene.lut = build_lut(scene.tf, scene.mapping, shader::kLutSize);
    return;
  }
  scene.lut.clear();
  for (const DrawnChannel& c : scene.channels) {
    const std::vector<float> table = build_lut(c.tf, scene.mapping, shader::kLutSize);
    scene.lut.insert(scene.lut.end(), table.begin(), table.end());
  }
}

SceneDesc describe(const Scene& scene, const RenderSettings& s) {
  SceneDesc d = scene.desc;
  d.description = "saved by sparsecast view";
  // A volume in memory (load_scene_from_memory) has no path: the scene is saved without one.
  if (!scene.input.empty()) d.volume.path = std::filesystem::absolute(scene.input).lexically_normal().string();
  d.volume.range = std::pair{scene.lo, scene.hi};
  const Camera& c = scene.camera;
  d.camera = {};
  d.camera.eye = c.eye, d.camera.at = c.at, d.camera.up = c.up, d.camera.fov = c.fov_deg, d.camera.ortho = c.ortho;
  if (c.ortho) d.camera.ortho_height = c.ortho_height;
  d.width = s.width, d.height = s.height;
  d.quality.sampling = s.sampling;
  d.quality.ess = AutoOr<EssMode>{s.ess};
  d.quality.filter = AutoOr<Filter>{s.filter};
  d.quality.cells = scene.cells;
  d.quality.ert = s.early_ray_termination;
  d.quality.ert_threshold = s.ert_threshold;
  if (s.opacity_table) d.quality.opacity_table = true;
  d.blend = BlendChoice{s.blend, s.iso_value};
  d.clip = clip_desc(s.clip);
  if (scene.budget_bytes) d.residency.budget_bytes = scene.budget_bytes;
  d.effects = s.effects;
  d.effect_overrides = {};
  // A 2D function replaces the 1D one (load_scene refuses both).
  if (s.effects.transfer_2d) d.tf.reset();
  else if (scene.channels.empty()) d.tf = scene.tf;
  // Several channels: the drawn ones in their order, each with its table (what the viewer edits).
  if (!scene.channels.empty()) {
    std::vector<uint32_t> shown;
    for (const DrawnChannel& c : scene.channels) {
      shown.push_back(c.index);
      ChannelLook look{.index = c.index, .tf = c.tf};
      d.channels = merge(ChannelsDesc{.looks = {look}}, d.channels);
    }
    d.channels.shown = shown;
    d.tf.reset();
  }
  return d;
}

}  // namespace sparsecast
