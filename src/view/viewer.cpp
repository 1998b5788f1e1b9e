// The viewer's frame loop: the engine's pumps, re-plans when the camera stops, frames at a reduced
// resolution while moving and refined ones when still, the panel, the frames log.
#include "view/viewer.hpp"

#include <imgui.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "app/cli_common.hpp"
#include "scene/overlays.hpp"
#include "util/error.hpp"
#include "shared_types.h"
#include "view/histogram.hpp"
#include "view/viewer_impl.hpp"

namespace sparsecast::view {
namespace {

// Resident set size, for the frames log (the soak's measure).
uint64_t rss_bytes() {
  std::FILE* f = std::fopen("/proc/self/statm", "r");
  if (!f) return 0;
  unsigned long long pages = 0, resident = 0;
  const int n = std::fscanf(f, "%llu %llu", &pages, &resident);
  std::fclose(f);
  return n == 2 ? resident * 4096ull : 0;
}

// The frames log, for the lost-display hook (which may not throw and runs just before _Exit).
AtomicFile* g_log = nullptr;

// Several channels: the table covers every channel of the file, so that one shown later is drawn
// over its whole range (before the renderer uploads anything).
Scene covering_every_channel(Scene scene) {
  cover_every_channel(scene);
  return scene;
}

// The effects and filter that draw one channel only (the renderer refuses them with several).
bool one_channel_only(const RenderSettings& s) {
  return s.effects.needs_gradient() || s.effects.transfer_2d || s.filter == Filter::Linear;
}

}  // namespace

Viewer::Viewer(Scene scene, const ViewOptions& o)
    : scene_(covering_every_channel(std::move(scene))), opt_(o),
      window_("sparsecast view: " + std::filesystem::path(scene_.input).filename().string(), int(scene_.settings.width),
              int(scene_.settings.height)),
      orbit_(scene_.camera, scene_.info.extent()), tf_(scene_.channels.empty() ? scene_.tf : scene_.channels[0].tf, scene_.lo, scene_.hi) {
  if (!opt_.replay.empty()) replay_.emplace(read_replay(opt_.replay));
  if (!opt_.frames_log.empty()) {
    log_ = std::make_unique<AtomicFile>(opt_.frames_log, Replace::kAlways);
    g_log = log_.get();
    Window::on_lost_display([] {
      try {
        if (g_log) g_log->commit();
      } catch (...) {  // exiting anyway: the temporary is left behind, named as such
      }
    });
  }
  gpu::ContextOptions context;
  context.instance_extensions = Window::required_instance_extensions();
  context.swapchain = true;
  gpu_ = std::make_unique<SceneRenderer>(scene_, context);
  // The viewer's live settings: what the device resolved the scene's "auto" to; the panel edits them.
  scene_.settings = gpu_->settings;
  install_callbacks();  // before the presenter's ImGui, which chains to them
  try {
    presenter_ = std::make_unique<Presenter>(gpu_->context, window_);
  } catch (...) {
    window_.destroy_surface();  // before the instance goes with gpu_
    throw;
  }
  VkPhysicalDeviceProperties device{};
  vkGetPhysicalDeviceProperties(gpu_->context.physical_device(), &device);
  max_side_ = int(std::min<uint32_t>(device.limits.maxImageDimension2D, kMaxWindowSide));
  window_.limit_size(max_side_);
  valid_settings_ = scene_.settings;
  panel_.settings = &scene_.settings;
  panel_.sparse = gpu_->streams();
  panel_.has_tf2d = scene_.settings.effects.transfer_2d;
  panel_.extent = scene_.info.extent();
  panel_.overlays = overlay_set(scene_.desc.overlays);
  if (!scene_.channels.empty()) {  // the renderer has the volumes: the list takes them over
    channels_ = std::make_unique<ChannelList>(scene_, 128, gpu_->streams());
    panel_.channels = channels_.get();
    panel_.histogram = channels_->histogram();
  } else {
    panel_.histogram = value_histogram(scene_, 128);
  }
  panel_.tf = &editor();
  panel_.budget_mib = double(gpu_->progress().budget_bytes) / (1024.0 * 1024.0);
  panel_.live.device = gpu_->context.device_name();
  panel_.live.volume = std::filesystem::path(scene_.input).filename().string() + " " + format_dims(scene_.info.dims);
  tf2d_lut_ = scene_.lut;
  apron_ = scene_.settings.effects.apron_voxels();
  std::printf("view: %s, %s; ready %.0f ms after start\n", panel_.live.volume.c_str(),
              gpu_->residency_note.empty() ? "dense" : gpu_->residency_note.c_str(), app::ms_since_process_start());
  std::fflush(stdout);
}

Viewer::~Viewer() {
  g_log = nullptr;
  presenter_.reset();  // the surface before the device and the instance
  gpu_.reset();
}

void Viewer::run() {
  start_ = Clock::now();
  try {
    while (!window_.should_close()) {
      if (opt_.exit_after > 0 && seconds_since(start_) >= opt_.exit_after) break;
      // Refined and still: nothing to draw until something happens (a replay's wait included).
      window_.poll(idle() ? 0.03 : 0.0);
      handle_queued_keys();
      if (replay_) replay_->step(seconds_since(start_), *this);
      frame();
    }
  } catch (...) {
    commit_log();  // the frames up to the error: what a failed replay is diagnosed from
    throw;
  }
  commit_log();
}

void Viewer::commit_log() {
  if (!log_) return;
  g_log = nullptr;
  log_->commit();
  log_.reset();
}

void Viewer::log_line(const std::string& line) {
  if (!log_) return;
  const std::string l = line + "\n";
  log_->write(l.data(), l.size());
  std::fflush(log_->handle());
}

ViewRays Viewer::rays_for(const Camera& camera, unsigned width, unsigned height) const {
  return gpu_->rays_for(camera, width, height);
}

// The new table: the scene's function and LUT, then the engine (sparse: re-planned, drawn once
// its stand-in is resident) or the renderer's maps (dense).
void Viewer::apply_tf(bool final) {
  const double since = std::chrono::duration<double, std::milli>(Clock::now() - last_tf_apply_).count();
  // While a point is dragged, re-plans are spaced by four times what the last one took.
  const double spacing = gpu_->streams() ? std::max(150.0, 4 * gpu_->plan_ms()) : 50.0;
  tf_dirty_ = true;
  refined_ = counted_ = false;
  last_change_ = Clock::now();
  if (!final && since < spacing) return;
  last_tf_apply_ = Clock::now();
  tf_dirty_ = false;
  if (scene_.settings.effects.transfer_2d) {
    scene_.lut = tf2d_lut_;
  } else if (channels_) {  // the selected channel's table is its editor's from now on
    channels_->table_edited();
    scene_.channels = channels_->drawn();
    build_tables(scene_);
  } else {
    scene_.tf = tf_.build();
    build_tables(scene_);
  }
  gpu_->set_table(scene_.lut);
  image_dirty_ = true;
}

void Viewer::apply_settings(bool restart) {
  try {
    validate(scene_.settings);
    if (scene_.settings.filter == Filter::Linear && !gpu_->renderer.filters_linearly(scene_.info.type))
      throw Error("this device cannot filter " + std::string(voxel_type_name(scene_.info.type)) +
                  " images linearly: the filter stays exact");
    if (channels_ && channels_->drawn_count() > 1 && one_channel_only(scene_.settings))
      throw Error("shading, gradient opacity, 2D transfer functions and the linear filter draw one channel: hide the "
                  "others first");
  } catch (const Error& e) {
    panel_.message = e.what();
    scene_.settings = valid_settings_;  // the edit is refused: the last valid settings stay
    return;
  }
  valid_settings_ = scene_.settings;
  image_dirty_ = true;
  refined_ = counted_ = false;
  // A blend mode that skips by another rule (minip: opaque samples): a dense volume's maps follow
  // at the next frame (VolumeRenderer::prepare_skipping), but which bricks a stream holds was
  // planned by the rule, so the engine starts over by the new one (skipping stays exact).
  RendererOptions options = gpu_->renderer.options();
  if (gpu_->streams() && skip_rule(scene_.settings, scene_.mapping) != options.skip) {
    options.skip = skip_rule(scene_.settings, scene_.mapping);
    gpu_->renderer.set_options(options);
    restart = true;
  }
  if (restart && gpu_->streams()) restart_stream();
}

void Viewer::apply_channel(const ChannelEdit& edit) {
  if (!channels_) {
    panel_.message = "this volume has one channel: its look is the transfer function";
    std::fprintf(stderr, "sparsecast: warning: %s\n", panel_.message.c_str());
    return;
  }
  bool set_changed = false;
  try {
    set_changed = channels_->apply(edit, one_channel_only(scene_.settings));
  } catch (const Error& e) {  // refused: the list is as it was (said in the panel and on stderr)
    panel_.message = e.what();
    std::fprintf(stderr, "sparsecast: warning: %s\n", e.what());
    return;
  }
  panel_.tf = &channels_->editor();
  panel_.histogram = channels_->histogram();
  if (!edit.visible && !edit.color && !edit.window && !edit.gamma && !edit.back_to_window) return;  // selected only
  scene_.channels = channels_->drawn();
  // A new set of drawn channels is uploaded again (the image stacks exactly the drawn ones, as
  // `render` does, so the frame is the one `render --scene` draws); a new look only rebuilds the
  // tables and the maps (set_table).
  if (set_changed) {
    try {
      if (gpu_->streams()) {  // the engine streams the set drawn now (issue 28), not restarted
        build_tables(scene_);
        gpu_->show_channels(scene_);
      } else {
        gpu_->renderer.upload_channels(channels_->volumes(), scene_.mapping, gpu_->block);
      }
    } catch (const Error& e) {  // e.g. the stacked channels past the device's 3D image limit
      // Checked before the previous volume is dropped: the drawn set goes back to it.
      channels_->apply(ChannelEdit{.index = edit.index, .visible = !*edit.visible}, false);
      scene_.channels = channels_->drawn();
      if (gpu_->streams()) build_tables(scene_), gpu_->show_channels(scene_);
      panel_.message = e.what();
      std::fprintf(stderr, "sparsecast: warning: %s\n", e.what());
      return;
    }
  }
  build_tables(scene_);
  gpu_->set_table(scene_.lut);
  panel_.message.clear();
  image_dirty_ = true;
  refined_ = counted_ = false;
}

// A new budget or sample apron: the engine starts over with the scene as it is now (camera,
// table, image size); a budget it refuses keeps the previous one.
void Viewer::restart_stream() {
  const uint64_t before = scene_.budget_bytes;
  scene_.camera = orbit_.camera();
  scene_.settings.width = presenter_->area_width(), scene_.settings.height = presenter_->height();
  try {
    gpu_->start_stream(scene_, scene_.settings);
    panel_.message.clear();
  } catch (const Error& e) {
    panel_.message = std::string("kept the previous budget: ") + e.what();
    scene_.budget_bytes = before;
    gpu_->start_stream(scene_, scene_.settings);
  }
  panel_.budget_mib = double(gpu_->progress().budget_bytes) / (1024.0 * 1024.0);
  view_dirty_ = false;
  image_dirty_ = true;
}

ImageRGBA Viewer::render_full() {
  RenderSettings s = scene_.settings;
  s.width = presenter_->area_width(), s.height = presenter_->height();
  ImageRGBA image = gpu_->renderer.render(rays_for(orbit_.camera(), s.width, s.height), s);
  draw_overlays(image, 0, 0, overlays_for(s));  // as render draws them (scene/overlays.hpp)
  return image;
}

void Viewer::draw_volume(unsigned scale) {
  RenderSettings s = scene_.settings;
  s.width = std::max(1u, presenter_->area_width() / scale), s.height = std::max(1u, presenter_->height() / scale);
  ViewRays rays;
  try {
    rays = rays_for(orbit_.camera(), s.width, s.height);
  } catch (const Error& e) {  // a camera driven somewhere absurd: back home
    panel_.message = std::string("camera reset: ") + e.what();
    orbit_.reset();
    camera_moved();
    return;
  }
  const auto t0 = Clock::now();
  gpu_->renderer.render(rays, s, image_);
  const double ms = seconds_since(t0) * 1e3;
  draw_overlays(image_, 0, 0, overlays_for(s));  // at the frame's (reduced) size
  panel_.live.render_ms = ms;
  presenter_->set_image(image_);
  shown_scale_ = scale;
  panel_.live.width = s.width, panel_.live.height = s.height;
  // The next moving frame's scale: the ray cast's time goes with the pixel count.
  if (scale > 1 || moving()) {
    const double per_pixel = ms / (double(s.width) * s.height);
    const double full_pixels = double(presenter_->area_width()) * presenter_->height();
    scale_ = std::clamp(unsigned(std::ceil(std::sqrt(per_pixel * full_pixels / opt_.target_ms))), 1u, 8u);
  }
}

void Viewer::note_refined() {
  refined_ = true;
  if (counted_) return;
  RenderSettings c = scene_.settings;
  c.width = presenter_->area_width(), c.height = presenter_->height();
  const FrameCounters n = gpu_->renderer.count(rays_for(orbit_.camera(), c.width, c.height), c);
  panel_.live.samples_per_ray = n.rays ? double(n.volume_samples) / double(n.rays) : 0;
  counted_ = true;
}

void Viewer::frame() {
  if (window_.minimised() || replay_minimised_ || !presenter_->sync_size()) {
    // Minimised: nothing to draw (never refined: a replay's wait_refined runs into its time-out);
    // the engine keeps streaming.
    if (frames_ > 0) gpu_->pump(10.0);
    window_.poll(0.05);
    image_dirty_ = true;
    refined_ = false;
    return;
  }
  if (presenter_->resized()) image_dirty_ = true, refined_ = counted_ = false;
  step_playback();
  // The image area: right of the docked panel (the whole window with the panel hidden). A new
  // area is a new image size and camera aspect: drawn again, and re-planned once still.
  if (presenter_->set_area(panel_width())) image_dirty_ = view_dirty_ = true, refined_ = counted_ = false;
  const bool move = moving();
  if (tf_dirty_ && (!move || panel_.dragging >= 0)) apply_tf(panel_.dragging < 0);
  const bool pending = gpu_->table_pending();
  // A table's stand-in arrived: the plan regains the room the previous table held.
  if (table_was_pending_ && !pending && !move) view_dirty_ = true;
  table_was_pending_ = pending;
  if (view_dirty_ && !move) {
    gpu_->set_view(orbit_.camera());  // re-plan once the camera stops (a dense volume: nothing to page)
    view_dirty_ = false;
    image_dirty_ = gpu_->streams() || image_dirty_;
  }
  // The first frame draws the stand-in before any pump (SceneRenderer::pump_interactive).
  const bool streamed = frames_ > 0 && gpu_->pump_interactive(move, complete_);
  const unsigned scale = move ? std::max(2u, scale_) : 1;
  if (image_dirty_ || streamed || scale != shown_scale_) {
    image_dirty_ = false;
    refined_ = false;
    draw_volume(scale);
  }
  // The engine's figures, counted once a frame (over every brick and block: ms on a large volume).
  LiveFigures& f = panel_.live;
  if (!move || frames_ % 8 == 0) f.progress = gpu_->progress();  // moving: every 8th
  complete_ = f.progress.complete() && !f.progress.table_pending;
  if (!move && shown_scale_ == 1 && complete_ && !view_dirty_ && !tf_dirty_ && !image_dirty_ && !refined_) note_refined();
  const double interval = seconds_since(last_present_) * 1e3;
  last_present_ = Clock::now();
  f.frame_ms = interval;
  f.fps = interval > 0 ? 1e3 / interval : 0;
  f.scale = shown_scale_, f.refined = refined_, f.moving = move, f.sparse = gpu_->streams();
  if (gpu_->streams()) {
    f.level = gpu_->stream->plan().level;
    f.bricks_needed = gpu_->stream->plan().plan.bricks_needed;
    f.bytes_resident = gpu_->stream->volume().resident_bytes();
    f.budget_bytes = f.progress.budget_bytes;
    f.bytes_dense = gpu_->bytes_dense;
  }
  presenter_->imgui().new_frame();
  if (panel_width() > 0) apply_panel(draw_panel(panel_, float(panel_width()), float(presenter_->height())));
  presenter_->present();
  ++frames_;
  log_frame(interval, move);
}

unsigned Viewer::panel_width() const {
  if (!opt_.panel || !panel_shown_) return 0;
  return std::min(kPanelWidth, presenter_->width() / 2);  // a narrow window keeps half for the image
}

void Viewer::apply_panel(const PanelEdits& edits) {
  if (edits.tf || edits.tf_released) apply_tf(edits.tf_released);
  if (edits.settings) {
    const unsigned apron = scene_.settings.effects.apron_voxels();
    apply_settings(apron != apron_);
    apron_ = scene_.settings.effects.apron_voxels();
  }
  if (edits.budget) {
    scene_.budget_bytes = uint64_t(panel_.budget_mib * 1024 * 1024);
    apply_settings(true);
  }
  if (edits.channel) apply_channel(*edits.channel);
  if (edits.reset) orbit_.reset(), camera_moved();
  if (edits.screenshot) keys_.push_back("p");
  if (edits.save_scene) keys_.push_back("s");
  if (edits.overlays) overlays(panel_.overlays);
  // Keyframes: the same handler as the replay's events (errors in the panel's line).
  ReplayEvent e;
  e.kind = ReplayEvent::Kind::Keyframe;
  if (edits.key_add) e.key = "add", keyframes(e);
  if (edits.key_remove >= 0) e.key = "remove", e.index = edits.key_remove, keyframes(e);
  if (edits.key_moved >= 0) e.key = "time", e.index = edits.key_moved, e.time = edits.key_time, keyframes(e);
  if (edits.play) e.kind = ReplayEvent::Kind::Play, keyframes(e);
  if (edits.save_timeline) e.kind = ReplayEvent::Kind::SaveTimeline, e.text = panel_.timeline_path, keyframes(e);
  if (edits.write_movie) {
    e.kind = ReplayEvent::Kind::WriteMovie, e.text = panel_.movie_path;
    e.index = panel_.movie_frames, e.fps = panel_.movie_fps;
    keyframes(e);
  }
}

void Viewer::log_frame(double interval_ms, bool move) {
  if (!log_) return;
  const LiveFigures& f = panel_.live;
  const StreamProgress& p = f.progress;
  char line[640];
  std::snprintf(line, sizeof line,
                "{\"frame\": %llu, \"t\": %.4f, \"frame_ms\": %.2f, \"render_ms\": %.2f, \"scale\": %u, \"width\": %u, "
                "\"height\": %u, \"moving\": %s, \"refined\": %s, \"level\": %u, \"bytes_resident\": %llu, "
                "\"bricks_pending\": %llu, \"bricks_resident\": %llu, \"blocks_fine\": %llu, \"blocks_coarse\": %llu, "
                "\"rss_bytes\": %llu, \"since_process_start_ms\": %.0f}",
                (unsigned long long)frames_, seconds_since(start_), interval_ms, f.render_ms, shown_scale_, f.width,
                f.height, move ? "true" : "false", refined_ ? "true" : "false", f.level,
                (unsigned long long)f.bytes_resident, (unsigned long long)p.bricks_pending,
                (unsigned long long)p.bricks_resident, (unsigned long long)p.blocks_fine,
                (unsigned long long)p.blocks_coarse, (unsigned long long)rss_bytes(), app::ms_since_process_start());
  log_line(line);
}

void run_viewer(Scene scene, const ViewOptions& options) {
  Viewer viewer(std::move(scene), options);
  viewer.run();
}

}  // namespace sparsecast::view
