#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "app/render_setup.hpp"
#include "core/error.hpp"
#include "core/image.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

struct RenderOptions {
  SceneOptions scene;
  std::string output, stats;
  unsigned frames = 0;
};

void run_render(const RenderOptions& o) {
  Scene scene = load_scene(o.scene, {o.output, o.stats});
  const RenderSettings& settings = scene.settings;
  SceneRenderer gpu(scene);
  gpu::Context& context = gpu.context;
  VolumeRenderer& renderer = gpu.renderer;
  const MapBuildTimes& maps = gpu.maps;
  const auto t_frame = std::chrono::steady_clock::now();
  const ImageRGBA image = renderer.render(scene.rays, settings);
  // Time to the first complete frame: device, upload (all resident bricks), maps, one frame.
  const double first_frame_ms =
      gpu.setup_ms + std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_frame).count();
  if (!o.output.empty()) write_png(image, o.output);

  const unsigned frames = o.stats.empty() ? o.frames : std::max(o.frames, 1u);
  if (frames == 0) {
    if (!o.output.empty())
      std::printf("wrote %s (%ux%u)\n", o.output.c_str(), settings.width, settings.height);
    return;
  }
  const std::vector<double> ms = renderer.time_frames(scene.rays, settings, frames);
  const FrameCounters counters = renderer.count(scene.rays, settings);
  const double med = median(ms), min = *std::min_element(ms.begin(), ms.end());
  std::printf("%s%ux%u, ess %s, %u frames: median %.2f ms, min %.2f ms; %llu samples/frame, %.1f Msamples/s\n",
              o.output.empty() ? "" : ("wrote " + o.output + "; ").c_str(), settings.width,
              settings.height, ess_mode_name(settings.ess), frames, med, min,
              (unsigned long long)counters.volume_samples,
              med > 0 ? counters.volume_samples / (med * 1e3) : 0.0);
  if (o.stats.empty()) return;
  const double occupied_blocks = occupied_block_fraction(renderer.read_occupancy());
  nlohmann::json stats = {
      {"device", context.device_name()},
      {"width", settings.width},
      {"height", settings.height},
      {"frames", frames},
      {"frame_ms_median", med},
      {"frame_ms_min", min},
      {"frame_ms", ms},
      {"samples_per_frame", counters.volume_samples},
      {"map_samples_per_frame", counters.map_samples},
      {"skipped_samples_per_frame", counters.skipped_samples},
      {"samples_per_ray", double(counters.volume_samples) / double(counters.rays)},
      {"samples_per_second", med > 0 ? counters.volume_samples / (med * 1e-3) : 0.0},
      {"ess", ess_mode_name(settings.ess)},
      {"block", scene.block},
      {"map_dims", renderer.grid().map},
      {"distance_map_ms", maps.distance_ms},
      {"occupancy_map_ms", maps.occupancy_ms},
      {"occupied_block_fraction", occupied_blocks},
      {"occupied_voxel_fraction", scene.volume.data.empty() ? nlohmann::json(nullptr)
                                                            : nlohmann::json(occupied_voxel_fraction(scene.volume, scene.lut, scene.mapping))},
      {"sampling", settings.sampling},
      {"ert", settings.early_ray_termination},
      {"volume", {{"path", o.scene.input},
                  {"dims", scene.info.dims},
                  {"type", voxel_type_name(scene.info.type)},
                  {"value_range", {scene.lo, scene.hi}}}},
  };
  stats.update(residency_json(scene, gpu));
  stats["host_memory"] = host_memory_json();
  stats["time_to_first_frame_ms"] = first_frame_ms;
  write_text_file(o.stats, stats.dump(2) + "\n");
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto o = std::make_shared<RenderOptions>();
  CLI::App* cmd = app.add_subcommand("render", "Ray-cast a volume to a PNG");
  add_scene_options(*cmd, o->scene);
  cmd->add_option("-o,--output", o->output, "Output PNG");
  cmd->add_option("--frames", o->frames, "Time N frames after a warm-up (GPU timestamps)");
  cmd->add_option("--stats", o->stats, "Write statistics JSON");
  cmd->callback([o] { run_render(*o); });
}

}  // namespace sparsecast::app
