#pragma once
// A loaded scene: the typed description (scene_desc.hpp) with its volume read, its table built,
// its camera placed. What every command and the viewer render from.
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/default_tf.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "io/scv_reader.hpp"
#include "scene/scene_desc.hpp"

namespace sparsecast {

struct Scene {
  SceneDesc desc;       // what was asked (merged and validated): what a saved scene repeats
  std::string input;    // the volume's path
  VolumeInfo info;      // the volume rendered (level 0)
  DenseVolume volume;   // its voxels, for the dense path only (empty when sparse)
  std::shared_ptr<ScvReader> reader;  // brick file input
  bool sparse = false;                // residency: sparse image of the brick file
  bool sparse_required = false;       // --residency sparse (no dense fallback)
  uint64_t budget_bytes = 0;          // 0: the default (stream::default_budget)
  uint64_t max_image_bytes = 0;       // 0: the device's limit
  unsigned progressive = 0;           // stream the fine bricks in this many batches
  double lo = 0, hi = 0;              // value range covered by the table
  TransferFunction tf;
  // The value histogram over [lo, hi] that the default table was chosen from (set only when no
  // table was given; scene_histogram makes it otherwise).
  std::optional<ValueHistogram> histogram;
  ValueMapping mapping;
  std::vector<float> lut;  // one table per channel drawn, one after another
  // A volume of several channels: those drawn (resolve_channels), their tables in `lut`, and on
  // the dense path their voxels (`volume` then stays empty). Empty for a single-channel volume.
  std::vector<DrawnChannel> channels;
  std::vector<DenseVolume> channel_volumes;
  Camera camera;
  ViewRays rays;
  LengthUnit unit = LengthUnit::Unknown;  // the spacing's (scene/overlays.hpp spacing_unit_of), for the scale bar
  // The quality asked for. Choices left to the device (ess, filter, block, cells "auto") are
  // below, unresolved; resolve_choices (scene/choices.hpp) makes them for a device.
  RenderSettings settings;
  AutoOr<EssMode> ess;
  AutoOr<Filter> filter;
  CellSkipping cells = CellSkipping::Auto;
  std::optional<unsigned> block;  // not given: auto_dense_block_size, or plan_stream for brick files
  gpu::DevicePreference device = gpu::DevicePreference::Auto;
};

// Checks everything that needs neither the volume nor the device (so that a typo fails in
// milliseconds; `outputs` are paths whose folder must exist), then reads the volume.
// `beside_index_build`: run on another thread while the in-place index of a Zarr input is built
// (convert/zarr_index.hpp, ensure_zarr_index's `beside`): a command's device creation.
Scene load_scene(const SceneDesc& desc, const std::vector<std::string>& outputs,
                 const std::function<void()>& beside_index_build = {});
// The same for a volume already in memory (the Python module's numpy arrays) instead of reading
// desc.volume.path (which may then be empty): the volume's spacing unless the description gives
// one, non-finite voxels replaced by the same rule.
Scene load_scene_from_memory(const SceneDesc& desc, DenseVolume volume);

// The camera a description asks for, placed for the volume (--view, or --eye/--at/--up over the
// default three-quarter view; --fov, --ortho).
Camera build_camera(const CameraDesc& camera, const VolumeInfo& info, const RenderSettings& settings);

// scene.lut from scene.tf, or with several channels from each drawn channel's table.
void build_tables(Scene& scene);

// The histogram the default transfer function is chosen from (core/default_tf.hpp): a volume in
// memory counts its voxels; a brick file its finest pyramid level of at most kDefaultTfSamples
// voxels. Over the scene's [lo, hi], kDefaultTfBins bins.
ValueHistogram scene_histogram(const Scene& scene);
// The level of a brick file that histograms are counted on: its finest of at most
// kDefaultTfSamples voxels (so never the whole of a large file).
uint32_t histogram_level(const ScvReader& reader);

// The scene as it stands (the camera, table, image size and quality now, `settings` as given,
// e.g. the settings a renderer resolved): the description a saved scene holds, which
// load_scene reads back into the same scene.
SceneDesc describe(const Scene& scene, const RenderSettings& settings);

}  // namespace sparsecast
