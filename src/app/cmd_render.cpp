#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "app/report.hpp"
#include "scene/overlays.hpp"
#include "scene/scene_options.hpp"
#include "scene/scene_renderer.hpp"
#include "util/error.hpp"
#include "core/image.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

struct RenderOptions {
  SceneArgs scene;
  std::string output, stats;
  unsigned frames = 0, progressive = 0;
  unsigned tile = 0;  // --tile N: tiles of N x N pixels (0: only images over kUntiledPixels, in kTile tiles)
};

// Large stills (issue 33): an image of more than kUntiledPixels is drawn in tiles of kTile x kTile
// pixels, a band of kTile rows at a time written to the PNG, so memory is one band of 8-bit rows
// and one tile of float pixels (8192x8192: 12 MiB and 4 MiB) instead of the 16 bytes a pixel of a
// whole float image (1 GiB), on the device and in the host.
constexpr uint64_t kUntiledPixels = uint64_t(4096) * 4096;
constexpr unsigned kTile = 512;

// Overlays (scene/overlays.hpp) are drawn into each tile with its offset: the untiled image's pixels.
void write_tiled_png(VolumeRenderer& renderer, const ViewRays& rays, const RenderSettings& s, unsigned tile,
                     const OverlayInputs& overlays, const std::string& path) {
  PngRowWriter png(path, s.width, s.height);
  std::vector<uint8_t> band(size_t(s.width) * std::min(tile, s.height) * 3);
  ImageRGBA part;
  for (unsigned y = 0; y < s.height; y += tile) {
    const unsigned rows = std::min(tile, s.height - y);
    for (unsigned x = 0; x < s.width; x += tile) {
      const unsigned cols = std::min(tile, s.width - x);
      // Tiles start on the 8x8 grid (tile is a multiple of 8): the pixels of the whole image.
      renderer.render_tile(rays, s, x, y, cols, rows, part);
      draw_overlays(part, x, y, overlays);
      for (unsigned r = 0; r < rows; ++r)
        for (unsigned c = 0; c < cols; ++c)
          for (int k = 0; k < 3; ++k)
            band[(size_t(r) * s.width + x + c) * 3 + k] = quantize_channel(part.at(c, r)[k]);
    }
    png.write_rows(band.data(), rows);
  }
  png.finish();
}

void run_render(const RenderOptions& o) {
  check_count(o.frames, kMaxFrames, "--frames");
  check_count(o.progressive, kMaxBatches, "--progressive");
  if (o.tile && (o.tile % 8 || o.tile > 16384)) throw Error("--tile must be a multiple of 8 up to 16384, not " + std::to_string(o.tile));
  // A Zarr input without its in-place index: the device is created while the index is built.
  std::unique_ptr<gpu::Context> made;
  const SceneDesc desc = o.scene.desc();
  Scene scene = load_scene(desc, {o.output, o.stats}, early_context(desc, made));
  scene.progressive = o.progressive;
  if (o.progressive && !scene.sparse) throw Error("--progressive streams a brick file with sparse residency");
  SceneRenderer gpu(scene, {}, std::move(made));
  const RenderSettings& settings = gpu.settings;  // as the device resolved the scene's choices
  gpu::Context& context = gpu.context;
  VolumeRenderer& renderer = gpu.renderer;
  const MapBuildTimes& maps = gpu.maps;
  const auto t_frame = std::chrono::steady_clock::now();
  // A large still (or --tile) in tiles, written as it is drawn; --progressive draws whole frames.
  const bool tiled = !o.progressive && (o.tile || uint64_t(settings.width) * settings.height > kUntiledPixels);
  ImageRGBA image;
  if (!tiled) image = renderer.render(gpu.rays, settings);
  else if (!o.output.empty())
    write_tiled_png(renderer, gpu.rays, settings, o.tile ? o.tile : kTile, overlay_inputs(scene, settings), o.output);
  // Time to the first frame: device, upload, maps, one frame. Without --progressive that frame
  // is complete; with it, the first frame shows the coarse stand-in only.
  const double first_frame_ms =
      gpu.setup_ms + std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_frame).count();
  const double first_frame_since_start_ms = ms_since_process_start();
  nlohmann::json progressive = nlohmann::json::array();
  double complete_frame_ms = first_frame_ms;
  if (o.progressive) {
    // The engine decodes the fine bricks on its worker, nearest first, while frames render; each
    // of the `progressive` batches is bound and written between two frames (pump), the maps
    // rebuilt, and a frame drawn with what is resident.
    VolumeStream& stream = *gpu.stream;
    const uint64_t planned = stream.progress().bricks_planned;
    // At most one batch per brick (N = 1,000,000 on an 18-brick file ran for minutes).
    const unsigned batches = unsigned(std::min<uint64_t>(o.progressive, std::max<uint64_t>(planned, 1)));
    if (batches < o.progressive)
      std::fprintf(stderr, "progressive: %u batches requested, %u used (one per needed brick at most)\n", o.progressive,
                   batches);
    const uint64_t per_batch = (planned + batches - 1) / batches;
    auto record = [&](const StreamStep& st, double wait_ms, double frame_ms) {
      const StreamProgress p = stream.progress();
      const uint64_t missing = gpu.plan.bricks_needed - p.bricks_resident;
      progressive.push_back({{"bricks_resident", p.bricks_resident}, {"bricks_missing", missing},
                             {"bricks_failed", p.bricks_failed}, {"blocks_uncovered", p.blocks_uncovered},
                             {"blocks_fine", p.blocks_fine}, {"blocks_coarse", p.blocks_coarse},
                             {"bytes_in_flight", p.bytes_in_flight}, {"wait_ms", wait_ms},
                             {"apply_ms", st.apply_ms}, {"maps_ms", st.maps_ms}, {"frame_ms", frame_ms},
                             {"since_process_start_ms", ms_since_process_start()},
                             {"t_ms", gpu.setup_ms + std::chrono::duration<double, std::milli>(
                                                         std::chrono::steady_clock::now() - t_frame).count()}});
      std::printf("progressive: %llu of %llu needed bricks resident, %llu missing\n",
                  (unsigned long long)p.bricks_resident, (unsigned long long)gpu.plan.bricks_needed,
                  (unsigned long long)missing);
    };
    record({}, 0, first_frame_ms - gpu.setup_ms);
    for (unsigned step = 1; step <= batches && !stream.progress().complete(); ++step) {
      // The one-shot command has nothing else to draw: it waits for a batch here, between frames
      // (a viewer would draw frames with what is resident instead).
      // The decoded backlog stays under VolumeStream::kBytesInFlight: a batch is applied in as
      // many pumps as that takes, the worker decoding the next bricks meanwhile.
      const uint64_t target = std::min<uint64_t>(uint64_t(step) * per_batch, planned);
      StreamStep st;
      double wait_ms = 0;
      for (unsigned idle = 0; stream.progress().bricks_resident + stream.progress().bricks_failed < target &&
                              !stream.progress().complete();) {
        // Nothing arriving for a while (it should not happen): finish() re-queues once, then
        // reports the bug instead of spinning.
        if (idle > 100) {
          stream.finish();
          break;
        }
        const auto ts = std::chrono::steady_clock::now();
        stream.wait_ready(target - stream.progress().bricks_resident, 1000.0);
        wait_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - ts).count();
        const StreamStep part = stream.pump(1e9, target - stream.progress().bricks_resident, true);
        idle = part.bricks_bound || part.bricks_failed || part.stand_in_bound ? 0 : idle + 1;
        st.bricks_bound += part.bricks_bound;
        st.bricks_failed += part.bricks_failed;
        st.apply_ms += part.apply_ms;
        st.maps_ms += part.maps_ms;
      }
      st.maps_ms += stream.rebuild_maps();
      const auto t0 = std::chrono::steady_clock::now();
      image = renderer.render(gpu.rays, settings);
      record(st, wait_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    stream.finish();  // anything the last batch left (bricks that failed are not retried)
    const StreamProgress p = stream.progress();
    gpu.upload.bricks_failed = p.bricks_failed;
    if (gpu.upload.first_error.empty()) gpu.upload.first_error = stream.first_error();
    gpu.plan.bricks_resident = p.bricks_resident;
    gpu.plan.bricks_missing = gpu.plan.bricks_needed - p.bricks_resident;
    gpu.coarse_bricks_resident = p.stand_in_bricks;
    warn_failed_bricks(p.bricks_failed, gpu.upload.first_error);
    if (p.bricks_failed) image = renderer.render(gpu.rays, settings);
    complete_frame_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_frame).count() + gpu.setup_ms;
  }
  if (!o.output.empty() && !tiled) {
    draw_overlays(image, 0, 0, overlay_inputs(scene, settings));  // over the frame as drawn (off by default)
    write_png(image, o.output);
  }
  if (scene.histogram && scene.tf.points.size() == 2)  // no table given: say what the rule chose
    std::printf("transfer function: default (docs/usage.md), grey ramp %.6g to %.6g, opacity 0 to %.6g\n",
                scene.tf.points[0].value, scene.tf.points[1].value, scene.tf.points[1].rgba[3]);

  const unsigned frames = o.stats.empty() ? o.frames : std::max(o.frames, 1u);
  if (frames == 0) {
    if (!o.output.empty())
      std::printf("wrote %s (%ux%u)\n", o.output.c_str(), settings.width, settings.height);
    return;
  }
  const std::vector<double> ms = time_frames_batched(renderer, gpu.rays, settings, frames);
  const FrameCounters counters = renderer.count(gpu.rays, settings);
  const double med = median(ms), min = *std::min_element(ms.begin(), ms.end());
  const PipelineKey ran = renderer.last_variant();  // what the timed frames ran
  std::printf("%s%ux%u, ess %s%s, filter %s, %u frames: median %.2f ms, min %.2f ms; %llu samples/frame, %.1f Msamples/s\n",
              o.output.empty() ? "" : ("wrote " + o.output + "; ").c_str(), settings.width,
              settings.height, ess_mode_name(ran.ess), ran.cells ? " + cells" : "", filter_name(ran.filter), frames, med, min,
              (unsigned long long)counters.volume_samples,
              med > 0 ? counters.volume_samples / (med * 1e3) : 0.0);
  if (o.stats.empty()) return;
  const double occupied_blocks = occupied_block_fraction(renderer.maps().read_occupancy());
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
      {"subgroup_size", context.subgroup_size()},
      {"sample_lanes_per_step", counters.sample_steps ? double(counters.volume_samples) / double(counters.sample_steps) : 0.0},
      {"map_lanes_per_step", counters.map_steps ? double(counters.map_samples) / double(counters.map_steps) : 0.0},
      {"samples_per_second", med > 0 ? counters.volume_samples / (med * 1e-3) : 0.0},
      {"ess", ess_mode_name(ran.ess)},        // as the timed frames ran (VolumeRenderer::last_variant)
      {"filter", filter_name(ran.filter)},
      {"opacity_correction", ran.opacity_table ? "table" : "exact"},
      {"blend", blend_text({ran.blend, settings.iso_value})},
      {"cell_skipping", ran.cells},
      {"visible_runs", ran.visible_runs},  // kSpecVisibleRuns: a dense volume reads the map less
      {"cell_map_ms", renderer.cells().ready() ? nlohmann::json({{"cells", renderer.cells().last_build().cells_ms},
                                                                  {"block_masks_and_upload", renderer.cells().last_build().masks_ms}})
                                                : nlohmann::json(nullptr)},
      {"visible_cell_fraction", renderer.cells().ready() ? nlohmann::json(renderer.cells().visible_fraction())
                                                          : nlohmann::json(nullptr)},
      {"block", gpu.block},
      {"map_dims", renderer.grid().map},
      {"distance_map_ms", maps.distance_ms},
      {"occupancy_map_ms", maps.occupancy_ms},
      {"occupied_block_fraction", occupied_blocks},
      {"occupied_voxel_fraction", scene.volume.data.empty() ? nlohmann::json(nullptr)
                                                            : nlohmann::json(occupied_voxel_fraction(scene.volume, scene.lut, scene.mapping))},
      {"sampling", settings.sampling},
      {"ert", settings.early_ray_termination},
      {"effects", effects_json(settings.effects)},
      {"volume", {{"path", scene.input},
                  {"dims", scene.info.dims},
                  {"type", voxel_type_name(scene.info.type)},
                  {"value_range", {scene.lo, scene.hi}}}},
  };
  stats.update(residency_json(scene, gpu));
  // The scene as drawn, in the scene file's form (the one serialiser): `render --scene` of it
  // repeats this frame.
  stats["scene"] = to_json(describe(scene, settings));
  stats["host_memory"] = host_memory_json();
  stats["time_to_first_frame_ms"] = first_frame_ms;  // from the device's creation
  stats["first_frame_since_process_start_ms"] = first_frame_since_start_ms;  // from exec
  stats["time_to_complete_frame_ms"] = complete_frame_ms;
  if (o.progressive) {
    stats["progressive"] = progressive;
    stats["stream_plan_ms"] = gpu.stream->timings().plan_ms;
    stats["stream_start_ms"] = gpu.stream->timings().start_ms;
  }
  write_text_file(o.stats, json_text(stats));
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto o = std::make_shared<RenderOptions>();
  CLI::App* cmd = app.add_subcommand("render", "Ray-cast a volume to a PNG");
  add_scene_options(*cmd, o->scene);
  cmd->add_option("-o,--output", o->output, "Output PNG");
  cmd->add_option("--frames", o->frames, "Time N frames after a warm-up (GPU timestamps)");
  cmd->add_option("--stats", o->stats, "Write statistics JSON");
  cmd->add_option("--tile", o->tile,
                  "Draw the image in tiles of N x N pixels (a multiple of 8), written to the PNG a band at a time; "
                  "images over 4096x4096 pixels are drawn in 512 x 512 tiles anyway. The same pixels as untiled");
  cmd->add_option("--progressive", o->progressive,
                  "Stream the fine bricks in N batches, nearest first, rendering a frame after each (the first "
                  "frame shows the coarse stand-in); the output is the last frame");
  cmd->callback([o] { run_render(*o); });
}

}  // namespace sparsecast::app
