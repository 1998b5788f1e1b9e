#pragma once
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {

// Options shared by `render` and `bench`: what to draw and how.
struct SceneOptions {
  std::string input, dims, type, spacing, range, tf, size = "512x512", view;
  std::string eye, at, up, ert = "on", device = "auto", ess = "chebyshev";
  double fov = 30.0, sampling = 1.0, ert_threshold = 0.99, ortho_height = 0.0, resume = 0.0;
  bool ortho = false;
  unsigned block = 4;
};
void add_scene_options(CLI::App& cmd, SceneOptions& o);

// Everything a renderer needs, checked and derived from the options.
struct Scene {
  DenseVolume volume;
  double lo = 0, hi = 0;  // value range covered by the table
  TransferFunction tf;
  ValueMapping mapping;
  std::vector<float> lut;
  Camera camera;
  ViewRays rays;
  RenderSettings settings;
  unsigned block = 4;
  gpu::DevicePreference device = gpu::DevicePreference::Auto;
};
// Validates every option that needs neither the volume nor the device first (so that a typo
// fails in milliseconds), then reads the volume. `outputs` are paths whose folder must exist.
Scene load_scene(const SceneOptions& o, const std::vector<std::string>& outputs);

// The device, the renderer with the scene's volume uploaded and its maps built for the scene's
// transfer function: what `render` and `bench` both start from.
struct SceneRenderer {
  explicit SceneRenderer(const Scene& scene);
  gpu::Context context;
  VolumeRenderer renderer;
  MapBuildTimes maps;
};

double median(std::vector<double> v);

// Writes `text` (a JSON document) to path through a temporary file and a rename.
void write_text_file(const std::string& path, const std::string& text);

}  // namespace sparsecast::app
