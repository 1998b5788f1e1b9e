#pragma once
// The scene layer's renderer: the device, the ray caster with the scene's volume and maps, and
// for brick files the streaming engine, with the device's choices made by resolve_choices.
#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "gpu/context.hpp"
#include "render/volume_renderer.hpp"
#include "scene/choices.hpp"
#include "scene/scene.hpp"
#include "stream/volume_stream.hpp"

namespace sparsecast {

struct SceneRenderer {
  // `options`: the device's extras (a viewer's presentation); the device itself is the scene's.
  // `made`: the scene's device already created (quietly; its line is printed here), e.g. while
  // load_scene built an in-place index (early_context); used when `options` asks for no extras.
  explicit SceneRenderer(const Scene& scene, const gpu::ContextOptions& options = {},
                         std::unique_ptr<gpu::Context> made = nullptr);
  // Sparse brick files: (re)starts the streaming engine for the scene (its budget, camera, table,
  // image size) drawn with `settings`, replacing the running one; the fields below describe the
  // new plan.
  void start_stream(const Scene& scene, const RenderSettings& settings);
  // One interface for a dense and a streamed volume (the viewer and the commands call these and
  // never ask which they hold):
  // the texel-space rays of the level drawn for a camera and image size;
  ViewRays rays_for(const Camera& camera, unsigned width, unsigned height) const;
  // a new camera (streamed: re-planned, the difference paged; dense: nothing to page);
  void set_view(const Camera& camera);
  // a new table (streamed: re-planned, drawn once its stand-in is resident; dense: maps rebuilt);
  void set_table(const std::vector<float>& lut);
  // the scene's drawn channels changed (a file of several channels; issue 28): a streamed file's
  // engine re-plans for them (VolumeStream::set_channels: a channel shown is streamed in, a hidden
  // one's pages freed, nothing restarted); a dense one uploads them (channel_volumes, or read).
  void show_channels(const Scene& scene);
  // bricks the engine decoded bound within `slice_ms` (dense: nothing to do, false);
  bool pump(double slice_ms);
  // the same as an interactive view pages (dense: false): while `moving` only a pending table's
  // stand-in is bound (at most 512 bricks every 0.3 s), otherwise whatever is decoded with the
  // maps deferred, rebuilt and drawn at most once a second (or when the last brick arrives);
  // true when the next frame shows something new. `complete`: the last frame was complete;
  bool pump_interactive(bool moving, bool complete);
  // what is resident and pending (dense: complete, nothing pending);
  StreamProgress progress() const;
  bool table_pending() const;
  double plan_ms() const;  // the last re-plan's time (0 for a dense volume)
  bool streams() const { return bool(stream); }

  std::unique_ptr<gpu::Context> owned_context;  // before `context`, which refers to it
  gpu::Context& context;
  VolumeRenderer renderer;
  // What resolve_choices made of the scene's "auto" for this device, and the settings frames are
  // drawn with (its settings, cells clamped to what the renderer built).
  RenderChoices choices;
  RenderSettings settings;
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

 private:
  Vec3 spacing_;  // the scene's (world units per voxel)
  std::chrono::steady_clock::time_point last_maps_ = std::chrono::steady_clock::now();  // pump_interactive
  uint64_t bound_since_draw_ = 0;  // bricks bound or unbound since the maps were rebuilt
};

// For load_scene's beside_index_build: creates, quietly, the device that `desc` asks for into
// `out` (left empty when that fails; SceneRenderer then creates it and reports the error).
std::function<void()> early_context(const SceneDesc& desc, std::unique_ptr<gpu::Context>& out);

// The one rule for bricks that could not be read (a CRC, a codec, an I/O error) or bound (past
// lavapipe's vm.max_map_count: the first error then says so), in render and stream alike: one warning with the count and the first error, bricks_failed in the stats, and
// exit status 0 (the frame is drawn without those bricks). Nothing is printed for 0.
void warn_failed_bricks(uint64_t failed, const std::string& first_error);

// The stats keys of the residency report (issue 5) for `render --stats` and `bench`.
nlohmann::json residency_json(const Scene& scene, const SceneRenderer& gpu);

}  // namespace sparsecast
