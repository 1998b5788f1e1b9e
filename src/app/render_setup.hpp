#pragma once
#include <CLI/CLI.hpp>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/residency.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "io/scv_reader.hpp"
#include "render/volume_renderer.hpp"
#include "stream/volume_stream.hpp"

namespace sparsecast::app {

// Options shared by `render` and `bench`: what to draw and how.
struct SceneOptions {
  std::string input, dims, type, spacing, range, tf, size = "512x512", view;
  std::string eye, at, up, ert = "on", device = "auto", ess = "auto", filter = "auto", cells = "auto";
  std::string residency = "auto", budget, max_image_bytes;
  double fov = 30.0, sampling = 1.0, ert_threshold = 0.99, ortho_height = 0.0;
  bool ortho = false;
  unsigned block = 0;  // 0: chosen (auto_dense_block_size for volumes in memory; plan_stream for brick files)
  // Scene file (--scene; app/scene_file.hpp): its transfer function when given inline, and its
  // effects, which the effect options below override.
  std::string scene, tf_json;
  Effects effects;
  std::string shading, jitter, gradient_opacity;  // "on"/"off"; gradient: "M:F,M:F,..." or "off"
  std::string tf2d;                               // 2D transfer function file, or "off"
  const CLI::App* cli = nullptr;                  // what the command line gave (scene merging)
};
void add_scene_options(CLI::App& cmd, SceneOptions& o);

// Everything a renderer needs, checked and derived from the options.
struct Scene {
  std::string input;    // the volume's path (from the command line or the scene file)
  VolumeInfo info;      // the volume rendered (level 0)
  DenseVolume volume;   // its voxels, for the dense path only (empty when sparse)
  std::shared_ptr<ScvReader> reader;  // brick file input
  bool sparse = false;                // residency: sparse image of the brick file
  bool sparse_required = false;       // --residency sparse (no dense fallback)
  uint64_t budget_bytes = 0;          // 0: the default (half the device heap)
  uint64_t max_image_bytes = 0;       // 0: the device's limit
  unsigned progressive = 0;           // render: stream the fine bricks in this many batches
  double lo = 0, hi = 0;  // value range covered by the table
  TransferFunction tf;
  ValueMapping mapping;
  std::vector<float> lut;
  Camera camera;
  ViewRays rays;
  RenderSettings settings;
  unsigned block = 4;        // dense volumes', and brick files' when given
  bool block_auto = true;    // not given: SceneRenderer (auto_dense_block_size) or plan_stream chooses
  bool filter_auto = true;   // --filter auto: SceneRenderer sets settings.filter for the device
  bool ess_auto = true;      // --ess auto: SceneRenderer sets settings.ess (auto_ess_mode)
  std::string cells = "auto";  // --cells auto|on|off: SceneRenderer sets settings.cells
  gpu::DevicePreference device = gpu::DevicePreference::Auto;
  // How the volume was described (--dims, --type, --spacing, --residency, --device as given,
  // empty when not): what a saved scene repeats so that it reads the same volume the same way.
  std::string dims_text, type_text, spacing_text, residency_text = "auto", device_text = "auto";
};
// Validates every option that needs neither the volume nor the device first (so that a typo
// fails in milliseconds), then reads the volume. `outputs` are paths whose folder must exist.
Scene load_scene(const SceneOptions& o, const std::vector<std::string>& outputs);

// The device, the renderer with the scene's volume uploaded and its maps built for the scene's
// transfer function: what `render` and `bench` both start from.
struct SceneRenderer {
  // `options`: the device's extras (a viewer's presentation); the device itself is the scene's.
  // --filter auto is resolved here: linear where the device filters the volume's format.
  explicit SceneRenderer(Scene& scene, const gpu::ContextOptions& options = {});
  // Sparse brick files: (re)starts the streaming engine for the scene (its budget, camera, table,
  // image size), replacing the running one; the fields below describe the new plan.
  void start_stream(const Scene& scene);
  gpu::Context context;
  VolumeRenderer renderer;
  // The rays in the texel space of the level that is rendered (scene.rays unless a sparse
  // brick file renders a coarser level because level 0 does not fit the device's images).
  ViewRays rays;
  MapBuildTimes maps;
  // Sparse path: what was chosen and why, and what residency cost.
  std::string residency_note;
  ResidencyPlan plan;
  ResidencyStats upload;
  uint32_t level = 0, volume_images = 1, coarse_level = 0;
  unsigned block = 4;  // the renderer's block size
  uint64_t coarse_bricks_resident = 0;
  uint64_t overhead_bytes = 0;  // maps and block ranges, counted in the budget
  // Streaming (scene.progressive): the engine that pages bricks while frames are drawn.
  std::unique_ptr<VolumeStream> stream;
  uint64_t bytes_dense = 0;
  double setup_ms = 0;  // device + upload + maps: time to the first frame, without the frame
};
// The stats keys of the residency report (issue 5) for `render --stats` and `bench`.
nlohmann::json residency_json(const Scene& scene, const SceneRenderer& gpu);
// Peak and current RSS and its parts, from /proc/self/status (empty where there is none).
nlohmann::json host_memory_json();
// "512M", "2G", "1.5GiB", "4096" (bytes) -> bytes; throws Error.
uint64_t parse_byte_size(const std::string& text, const std::string& option);

double median(std::vector<double> v);

// Writes `text` (a JSON document) to path through a temporary file and a rename.
void write_text_file(const std::string& path, const std::string& text);

}  // namespace sparsecast::app
