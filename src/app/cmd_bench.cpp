// `sparsecast bench`: one volume, one transfer function, each skipping mode with ERT off (as in
// the paper's Table 1) and on; prints a Table-1-style row and JSON.
#include <cstdio>
#include <cstring>
#include <memory>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "app/report.hpp"
#include "scene/scene_options.hpp"
#include "scene/scene_renderer.hpp"
#include "util/error.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

struct BenchOptions {
  SceneArgs scene;
  std::string json, label;
  unsigned frames = 5;
};

void run_bench(const BenchOptions& o) {
  SceneDesc defaults;  // bench's own: the paper's Table 1 looks along z
  defaults.camera.view = "+z";
  defaults.width = defaults.height = 1200;  // the paper's viewport
  SceneDesc desc = o.scene.desc(defaults);
  // bench compares --ess none with skipping, and none reads every voxel: dense residency.
  if (desc.residency.mode == ResidencyMode::Sparse) throw Error("bench times --ess none too, which needs --residency dense");
  desc.residency.mode = ResidencyMode::Dense;
  if (o.frames == 0) throw Error("--frames must be at least 1");
  check_count(o.frames, kMaxFrames, "--frames");
  require_utf8(o.label, "--label");
  Scene scene = load_scene(desc, {o.json});
  SceneRenderer gpu(scene);
  gpu::Context& context = gpu.context;
  VolumeRenderer& renderer = gpu.renderer;
  const MapBuildTimes& maps = gpu.maps;
  const double occupied_blocks = occupied_block_fraction(renderer.maps().read_occupancy());
  const double occupied_voxels = occupied_voxel_fraction(scene.volume, scene.lut, scene.mapping);

  nlohmann::json result = {
      {"label", o.label.empty() ? scene.input : o.label},
      {"device", context.device_name()},
      {"volume", scene.input},
      {"dims", scene.info.dims},
      {"width", gpu.settings.width},
      {"height", gpu.settings.height},
      {"block", gpu.block},
      {"frames", o.frames},
      {"occupied_voxel_fraction", occupied_voxels},
      {"occupied_block_fraction", occupied_blocks},
      {"distance_map_ms", maps.distance_ms},
      {"occupancy_map_ms", maps.occupancy_ms},
      {"filter", filter_name(gpu.settings.filter)},
      {"runs", nlohmann::json::array()},
  };
  // The skipping variants without cell skipping, then Chebyshev with it ("cells", where the
  // volume has a cell map: dense, integer, B = 4, and --cells auto on a CPU device or on;
  // measured on every table, also where auto would not take it).
  const bool cells = gpu.settings.cells != CellSkipping::Off && renderer.cells().available();
  struct Variant {
    const char* name;
    EssMode mode;
    bool cells;
  };
  std::vector<Variant> variants = {{"none", EssMode::None, false},
                                   {"block", EssMode::Block, false},
                                   {"chebyshev", EssMode::Chebyshev, false},
                                   {"anisotropic", EssMode::Anisotropic, false}};
  if (cells) variants.push_back({"cells", EssMode::Chebyshev, true});
  result["cell_skipping"] = cells;
  std::printf("%-28s %5s %9s %9s %11s %13s %15s %15s %15s %9s %9s\n", "volume", "ERT", "occ vox%", "occ blk%",
              "none ms", "block ms (x)", "cheb ms (x)", "aniso ms (x)", "cells ms (x)", "spr none", "spr cheb");
  for (bool ert : {false, true}) {
    RenderSettings s = gpu.settings;
    s.early_ray_termination = ert;
    double baseline_ms = 0;
    ImageRGBA baseline;
    nlohmann::json row;
    for (const Variant& v : variants) {
      const EssMode mode = v.mode;
      s.ess = mode;
      s.cells = v.cells ? CellSkipping::On : CellSkipping::Off;
      const ImageRGBA image = renderer.render(gpu.rays, s);
      const auto ms = time_frames_batched(renderer, gpu.rays, s, o.frames);
      const FrameCounters c = renderer.count(gpu.rays, s);
      const double med = median(ms);
      bool identical = true;
      if (mode == EssMode::None) {
        baseline_ms = med;
        baseline = image;
      } else {
        identical = std::memcmp(image.pixels.data(), baseline.pixels.data(),
                                image.pixels.size() * sizeof(float)) == 0;
      }
      row[v.name] = {{"frame_ms_median", med},
                                  {"frame_ms", ms},
                                  {"speedup", baseline_ms / med},
                                  {"samples_per_frame", c.volume_samples},
                                  {"samples_per_ray", double(c.volume_samples) / double(c.rays)},
                                  {"map_samples_per_ray", double(c.map_samples) / double(c.rays)},
                                  {"skipped_per_ray", double(c.skipped_samples) / double(c.rays)},
                                  {"sample_steps_per_ray", double(c.sample_steps) / double(c.rays)},
                                  {"map_steps_per_ray", double(c.map_steps) / double(c.rays)},
                                  {"bit_identical_to_none", identical}};
      if (!identical)
        std::fprintf(stderr, "warning: %s image differs from none (ERT %s)\n", v.name, ert ? "on" : "off");
    }
    row["ert"] = ert;
    result["runs"].push_back(row);
    const std::string name = o.label.empty() ? scene.input.substr(scene.input.rfind('/') + 1) : o.label;
    const auto column = [&](const char* v) {
      if (!row.contains(v)) return std::string("            -");
      char text[32];
      std::snprintf(text, sizeof text, "%8.1f (%4.1fx)", row[v]["frame_ms_median"].get<double>(),
                    row[v]["speedup"].get<double>());
      return std::string(text);
    };
    std::printf("%-28.28s %5s %9.3f %9.3f %11.1f %s %s %s %s %9.1f %9.1f\n", name.c_str(), ert ? "on" : "off",
                100 * occupied_voxels, 100 * occupied_blocks, baseline_ms, column("block").c_str(),
                column("chebyshev").c_str(), column("anisotropic").c_str(), column("cells").c_str(),
                row["none"]["samples_per_ray"].get<double>(), row["chebyshev"]["samples_per_ray"].get<double>());
  }
  std::printf("distance map %ux%ux%u blocks: %.2f ms (occupancy %.2f ms; octant maps %.2f ms; maps built on the %s)\n",
              renderer.grid().map[0], renderer.grid().map[1], renderer.grid().map[2],
              maps.distance_ms, maps.occupancy_ms, renderer.maps().octant_build_ms(),
              renderer.maps().builds_on_host() ? "host" : "device");
  result["octant_maps_ms"] = renderer.maps().octant_build_ms();
  if (!o.json.empty()) write_text_file(o.json, json_text(result));
}

}  // namespace

void add_bench_command(CLI::App& app) {
  auto o = std::make_shared<BenchOptions>();
  CLI::App* cmd = app.add_subcommand(
      "bench", "Time every skipping mode (ERT off and on) on one volume: a Table-1-style row");
  add_scene_options(*cmd, o->scene, "1200x1200");
  cmd->add_option("--frames", o->frames, "Timed frames per mode")->capture_default_str();
  cmd->add_option("--json", o->json, "Write the results as JSON");
  cmd->add_option("--label", o->label, "Name of the row");
  cmd->callback([o] { run_bench(*o); });
}

}  // namespace sparsecast::app
