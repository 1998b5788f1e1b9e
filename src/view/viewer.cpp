#include "view/viewer.hpp"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <imgui.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <random>

#include "app/cli_common.hpp"
#include "app/scene_file.hpp"
#include "core/atomic_file.hpp"
#include "core/error.hpp"
#include "shared_types.h"
#include "view/histogram.hpp"
#include "view/orbit.hpp"
#include "view/panel.hpp"
#include "view/presenter.hpp"
#include "view/replay.hpp"

namespace sparsecast::view {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// Resident set size, for the frames log (the soak's measure).
uint64_t rss_bytes() {
  std::FILE* f = std::fopen("/proc/self/statm", "r");
  if (!f) return 0;
  unsigned long long pages = 0, resident = 0;
  const int n = std::fscanf(f, "%llu %llu", &pages, &resident);
  std::fclose(f);
  return n == 2 ? resident * 4096ull : 0;
}

// Frames log: one JSON line per frame, through a temporary file renamed at the end (also when the
// display is lost: the window's exit hook commits it).
AtomicFile* g_log = nullptr;

class Viewer final : public Replay::Handler {
 public:
  Viewer(app::Scene scene, const ViewOptions& o)
      : scene_(std::move(scene)), opt_(o), window_("sparsecast view: " + std::filesystem::path(scene_.input).filename().string(),
                                                  int(scene_.settings.width), int(scene_.settings.height)),
        orbit_(scene_.camera, scene_.info.extent()), tf_(scene_.tf, scene_.lo, scene_.hi) {
    if (!opt_.replay.empty()) replay_.emplace(read_replay(opt_.replay));
    if (!opt_.frames_log.empty()) {
      log_ = std::make_unique<AtomicFile>(opt_.frames_log, true);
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
    gpu_ = std::make_unique<app::SceneRenderer>(scene_, context);
    presenter_ = std::make_unique<Presenter>(gpu_->context, window_);
    install_callbacks();
    panel_.tf = &tf_;
    panel_.settings = &scene_.settings;
    panel_.sparse = bool(gpu_->stream);
    panel_.has_tf2d = scene_.settings.effects.transfer_2d;
    panel_.histogram = value_histogram(scene_, 128);
    panel_.budget_mib = double(gpu_->plan.budget_bytes) / (1024.0 * 1024.0);
    panel_.live.device = gpu_->context.device_name();
    panel_.live.volume = std::filesystem::path(scene_.input).filename().string() + " " + format_dims(scene_.info.dims);
    tf2d_lut_ = scene_.lut;
    apron_ = scene_.settings.effects.apron_voxels();
    std::printf("view: %s, %s; first image %.0f ms after start\n", panel_.live.volume.c_str(),
                gpu_->residency_note.empty() ? "dense" : gpu_->residency_note.c_str(), app_ms());
    std::fflush(stdout);
  }

  ~Viewer() override {
    g_log = nullptr;
    presenter_.reset();  // before the device
    gpu_.reset();
  }

  void run() {
    start_ = Clock::now();
    try {
      while (!window_.should_close()) {
        const double now = seconds_since(start_);
        if (opt_.exit_after > 0 && now >= opt_.exit_after) break;
        window_.poll(idle() ? 0.03 : 0.0);
        if (replay_) replay_->step(seconds_since(start_), *this);
        frame();
      }
    } catch (...) {
      commit_log();  // the frames up to the error: what a failed replay is diagnosed from
      throw;
    }
    commit_log();
  }
  void commit_log() {
    if (!log_) return;
    g_log = nullptr;
    log_->commit();
    log_.reset();
  }

  // --- Replay::Handler (the mouse and keyboard callbacks call the same functions) ---
  void drag(int button, double x, double y, int phase) override {
    if (phase == 0) return press(button, x, y, false);
    move(x, y);
    if (phase == 2) release();
  }
  void wheel(double steps) override {
    orbit_.zoom(steps);
    camera_moved();
  }
  void key(const std::string& name) override;
  void tf(const ReplayEvent& e) override;
  void camera(const Camera& c) override {
    Camera cam = c;
    cam.ortho = false;
    orbit_.set_camera(cam);
    camera_moved();
  }
  bool refined() const override { return refined_; }
  void mark(const std::string& name) override {
    std::printf("mark %s\n", name.c_str());
    std::fflush(stdout);
    log_line("{\"mark\": \"" + name + "\", \"t\": " + std::to_string(seconds_since(start_)) + "}");
  }
  void screenshot(const std::string& path) override;
  void save_scene(const std::string& path) override;
  void window(const ReplayEvent& e) override {
    if (e.kind == ReplayEvent::Kind::Resize) window_.set_size(e.width, e.height);
    if (e.kind == ReplayEvent::Kind::Minimise) window_.iconify(true);
    if (e.kind == ReplayEvent::Kind::Restore) window_.iconify(false);
    if (e.kind == ReplayEvent::Kind::Close) window_.request_close();
  }

 private:
  static double app_ms() { return app::ms_since_process_start(); }
  void install_callbacks();
  void press(int button, double x, double y, bool shift) {
    drag_button_ = shift && button == 0 ? 2 : button;
    last_x_ = x, last_y_ = y;
  }
  void move(double x, double y) {
    if (drag_button_ < 0) return;
    const double dx = x - last_x_, dy = y - last_y_;
    last_x_ = x, last_y_ = y;
    if (dx == 0 && dy == 0) return;
    const double h = std::max(1u, presenter_->height());
    if (drag_button_ == 0) orbit_.rotate(dx, dy, h);
    else if (drag_button_ == 2) orbit_.pan(dx, dy, h);
    else orbit_.zoom(-dy / 20.0);
    camera_moved();
  }
  void release() { drag_button_ = -1; }
  void camera_moved() {
    last_change_ = Clock::now();
    view_dirty_ = image_dirty_ = true;
  }
  bool moving() const { return drag_button_ >= 0 || panel_.dragging >= 0 || seconds_since(last_change_) < 0.3; }
  bool idle() const { return refined_ && !moving() && (!replay_ || replay_->done()); }
  void apply_tf(bool final);
  void apply_settings(bool restart);
  void restart_stream();
  void frame();
  bool pump(bool moving);
  void draw_volume(unsigned scale);
  Camera current_camera() const;
  ImageRGBA render_full();
  void log_line(const std::string& line) {
    if (!log_) return;
    const std::string l = line + "\n";
    log_->write(l.data(), l.size());
    std::fflush(log_->handle());
  }

  app::Scene scene_;
  ViewOptions opt_;
  Window window_;
  Orbit orbit_;
  TfModel tf_;
  std::unique_ptr<AtomicFile> log_;
  std::unique_ptr<app::SceneRenderer> gpu_;
  std::unique_ptr<Presenter> presenter_;
  std::optional<Replay> replay_;
  PanelState panel_;
  std::vector<float> tf2d_lut_;  // the 2D function's envelope, to return to when it is turned on again
  Clock::time_point start_ = Clock::now(), last_change_ = Clock::now() - std::chrono::hours(1);
  Clock::time_point last_present_ = Clock::now(), last_tf_apply_ = Clock::now(), last_maps_ = Clock::now();
  int drag_button_ = -1;
  double last_x_ = 0, last_y_ = 0;
  bool view_dirty_ = false, image_dirty_ = true, tf_dirty_ = false, refined_ = false, counted_ = false;
  unsigned scale_ = 1, shown_scale_ = 0;
  unsigned apron_ = 1;  // the effects' sample apron the engine planned for
  double full_ms_ = 0;  // the last full-resolution ray cast
  uint64_t frames_ = 0;
  uint64_t bound_since_draw_ = 0;  // bricks bound or unbound since the maps were rebuilt
  int shots_ = 0;
};

void Viewer::install_callbacks() {
  GLFWwindow* w = window_.handle();
  glfwSetWindowUserPointer(w, this);
  glfwSetMouseButtonCallback(w, [](GLFWwindow* w, int button, int action, int mods) {
    auto* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    double x, y;
    glfwGetCursorPos(w, &x, &y);
    const int b = button == GLFW_MOUSE_BUTTON_LEFT ? 0 : button == GLFW_MOUSE_BUTTON_RIGHT ? 1 : 2;
    if (action == GLFW_PRESS && !v->presenter_->imgui().wants_mouse()) v->press(b, x, y, mods & GLFW_MOD_SHIFT);
    if (action == GLFW_RELEASE) v->release();
  });
  glfwSetCursorPosCallback(w, [](GLFWwindow* w, double x, double y) {
    static_cast<Viewer*>(glfwGetWindowUserPointer(w))->move(x, y);
  });
  glfwSetScrollCallback(w, [](GLFWwindow* w, double, double dy) {
    auto* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    if (!v->presenter_->imgui().wants_mouse()) v->wheel(dy);
  });
  glfwSetKeyCallback(w, [](GLFWwindow* w, int key, int, int action, int mods) {
    auto* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    if (action != GLFW_PRESS || v->presenter_->imgui().wants_keyboard()) return;
    const bool shift = mods & GLFW_MOD_SHIFT;
    std::string name;
    if (key == GLFW_KEY_ESCAPE) name = "escape";
    else if (key >= GLFW_KEY_A && key <= GLFW_KEY_Z) name = std::string(1, char((shift ? 'A' : 'a') + (key - GLFW_KEY_A)));
    if (!name.empty()) v->key(name);
  });
}

void Viewer::key(const std::string& name) {
  const unsigned w = presenter_->width(), h = presenter_->height();
  if (name == "x" || name == "y" || name == "z") orbit_.axis("+" + name, w, h), camera_moved();
  else if (name == "X" || name == "Y" || name == "Z") orbit_.axis("-" + std::string(1, char(name[0] - 'A' + 'a')), w, h), camera_moved();
  else if (name == "r") orbit_.reset(), camera_moved();
  else if (name == "p") screenshot(opt_.screenshot_prefix + "-" + std::to_string(++shots_) + ".png");
  else if (name == "s") save_scene(opt_.screenshot_prefix + "-" + std::to_string(++shots_) + ".json");
  else if (name == "q" || name == "escape") window_.request_close();
}

void Viewer::tf(const ReplayEvent& e) {
  if (e.steps >= 0) {  // the soak's random edit: one interior point moved
    std::mt19937 rng(uint32_t(e.steps));
    const auto& pts = tf_.points();
    const size_t i = std::uniform_int_distribution<size_t>(0, pts.size() - 1)(rng);
    const double span = tf_.range_hi() - tf_.range_lo();
    tf_.move(i, pts[i].value + span * 0.05 * std::uniform_real_distribution<double>(-1, 1)(rng),
             pts[i].alpha + 0.2 * std::uniform_real_distribution<double>(-1, 1)(rng));
  }
  if (!e.points.empty()) tf_.set_points(e.points);
  if (!e.text.empty()) tf_.set_colormap(e.text);
  if (e.window) tf_.set_window((*e.window)[0], (*e.window)[1]);
  apply_tf(true);
}

Camera Viewer::current_camera() const { return orbit_.camera(); }

// The new table: the scene's function and LUT, then the engine (sparse: re-planned, drawn once
// its stand-in is resident) or the renderer's maps (dense).
void Viewer::apply_tf(bool final) {
  const double since = std::chrono::duration<double, std::milli>(Clock::now() - last_tf_apply_).count();
  // While a point is dragged, re-plans are spaced by four times what the last one took.
  const double spacing = gpu_->stream ? std::max(150.0, 4 * gpu_->stream->timings().plan_ms) : 50.0;
  tf_dirty_ = true;
  last_change_ = Clock::now();
  if (!final && since < spacing) return;
  last_tf_apply_ = Clock::now();
  tf_dirty_ = false;
  if (scene_.settings.effects.transfer_2d) {
    scene_.lut = tf2d_lut_;
  } else {
    scene_.tf = tf_.build();
    scene_.lut = build_lut(scene_.tf, scene_.mapping, shader::kLutSize);
  }
  if (gpu_->stream) gpu_->stream->set_transfer_function(scene_.lut);
  else gpu_->maps = gpu_->renderer.set_lut(scene_.lut);
  image_dirty_ = true;
  refined_ = counted_ = false;
}

void Viewer::apply_settings(bool restart) {
  try {
    validate(scene_.settings);
  } catch (const Error& e) {
    panel_.message = e.what();
    return;
  }
  image_dirty_ = true;
  refined_ = counted_ = false;
  if (restart && gpu_->stream) restart_stream();
}

// A new budget or sample apron: the engine starts over with the scene as it is now (camera,
// table, image size); a budget it refuses keeps the previous one.
void Viewer::restart_stream() {
  const uint64_t before = scene_.budget_bytes;
  scene_.camera = current_camera();
  scene_.settings.width = presenter_->width(), scene_.settings.height = presenter_->height();
  try {
    gpu_->start_stream(scene_);
    panel_.message.clear();
  } catch (const Error& e) {
    panel_.message = std::string("kept the previous budget: ") + e.what();
    scene_.budget_bytes = before;
    gpu_->start_stream(scene_);
  }
  view_dirty_ = false;
}

ImageRGBA Viewer::render_full() {
  RenderSettings s = scene_.settings;
  s.width = presenter_->width(), s.height = presenter_->height();
  const Camera cam = current_camera();
  const ViewRays rays = gpu_->stream ? gpu_->stream->rays_for(cam, s.width, s.height)
                                     : make_view_rays(cam, scene_.info.spacing, s.width, s.height);
  return gpu_->renderer.render(rays, s);
}

void Viewer::draw_volume(unsigned scale) {
  RenderSettings s = scene_.settings;
  s.width = std::max(1u, presenter_->width() / scale), s.height = std::max(1u, presenter_->height() / scale);
  const Camera cam = current_camera();
  ViewRays rays;
  try {
    rays = gpu_->stream ? gpu_->stream->rays_for(cam, s.width, s.height)
                        : make_view_rays(cam, scene_.info.spacing, s.width, s.height);
  } catch (const Error& e) {  // a camera the user drove somewhere absurd: back home
    panel_.message = std::string("camera reset: ") + e.what();
    orbit_.reset();
    return;
  }
  const auto t0 = Clock::now();
  const ImageRGBA image = gpu_->renderer.render(rays, s);
  const double ms = seconds_since(t0) * 1e3;
  panel_.live.render_ms = ms;
  if (scale == 1) full_ms_ = ms;
  presenter_->set_image(image);
  shown_scale_ = scale;
  panel_.live.width = s.width, panel_.live.height = s.height;
  // The next moving frame's scale: the ray cast's time goes with the pixel count.
  const double target = opt_.target_ms;
  if (scale > 1 || moving()) {
    const double per_pixel = ms / (double(s.width) * s.height);
    const double full_pixels = double(presenter_->width()) * presenter_->height();
    unsigned want = unsigned(std::ceil(std::sqrt(per_pixel * full_pixels / target)));
    scale_ = std::clamp(want, 1u, 8u);
  }
}

// Bricks the worker decoded go to the device between frames. A pump also re-derives the level's
// block ranges and a map rebuild follows: costs that do not shrink with the batch (a quarter of a
// second on the pig heart). So the viewer binds whatever is decoded each frame with the maps
// deferred, and rebuilds the maps and draws the bricks bound so far once a second (or when the
// last brick arrives); meanwhile the frames re-present the last image, leaving the cores to the
// decoding. While moving nothing is bound (the worker keeps decoding ahead, up to its backlog):
// a pump would cost frames their rate. The first frame draws the stand-in before any pump.
bool Viewer::pump(bool move) {
  VolumeStream& stream = *gpu_->stream;
  if (move || frames_ == 0) return false;
  if (!move && !stream.progress().complete()) stream.wait_ready(1024, 30.0);
  const StreamStep st = stream.pump(1e9, ~0ull, true);
  bound_since_draw_ += st.bricks_bound + st.stand_in_bound + st.bricks_unbound + st.stand_in_unbound;
  const bool changed = st.changed || bound_since_draw_ > 0;
  if (!changed) return false;
  if (seconds_since(last_maps_) < 1.0 && !stream.progress().complete()) return false;
  stream.rebuild_maps();
  last_maps_ = Clock::now();
  bound_since_draw_ = 0;
  return true;
}

void Viewer::frame() {
  if (!presenter_->sync_size()) {
    // Minimised: nothing to draw; the engine keeps streaming.
    if (gpu_->stream) gpu_->stream->pump(10.0);
    window_.poll(0.05);
    image_dirty_ = true;
    return;
  }
  const bool move = moving();
  if (tf_dirty_ && (!move || panel_.dragging >= 0)) apply_tf(panel_.dragging < 0);
  if (view_dirty_ && !move && gpu_->stream) {
    gpu_->stream->set_view(current_camera());  // re-plan once the camera stops
    view_dirty_ = false;
  }
  bool streamed = false;
  if (gpu_->stream) streamed = pump(move);
  const unsigned scale = move ? std::max(2u, scale_) : 1;
  if (image_dirty_ || streamed || scale != shown_scale_) {
    image_dirty_ = false;
    refined_ = false;
    draw_volume(scale);
  }
  const bool complete = !gpu_->stream || gpu_->stream->progress().complete();
  if (!move && shown_scale_ == 1 && complete && !view_dirty_ && !tf_dirty_ && !refined_) {
    refined_ = true;
    if (!counted_) {
      const RenderSettings& s = scene_.settings;
      RenderSettings c = s;
      c.width = presenter_->width(), c.height = presenter_->height();
      const ViewRays rays = gpu_->stream ? gpu_->stream->rays_for(current_camera(), c.width, c.height)
                                         : make_view_rays(current_camera(), scene_.info.spacing, c.width, c.height);
      const FrameCounters n = gpu_->renderer.count(rays, c);
      panel_.live.samples_per_ray = n.rays ? double(n.volume_samples) / double(n.rays) : 0;
      counted_ = true;
    }
  }
  // Live figures and the panel.
  LiveFigures& f = panel_.live;
  const double interval = seconds_since(last_present_) * 1e3;
  last_present_ = Clock::now();
  f.frame_ms = interval;
  f.fps = interval > 0 ? 1e3 / interval : 0;
  f.scale = shown_scale_, f.refined = refined_, f.moving = move, f.sparse = bool(gpu_->stream);
  if (gpu_->stream) {
    f.progress = gpu_->stream->progress();
    f.level = gpu_->stream->plan().level;
    f.bricks_needed = gpu_->stream->plan().plan.bricks_needed;
    f.bytes_resident = gpu_->renderer.resident_bytes();
    f.budget_bytes = f.progress.budget_bytes;
    f.bytes_dense = gpu_->bytes_dense;
  }
  presenter_->imgui().new_frame();
  if (opt_.panel) {
    const PanelEdits edits = draw_panel(panel_);
    if (edits.tf || edits.tf_released) apply_tf(edits.tf_released);
    const unsigned apron = scene_.settings.effects.apron_voxels();
    if (edits.settings) {
      apply_settings(apron != apron_);
      apron_ = apron;
    }
    if (edits.budget) {
      scene_.budget_bytes = uint64_t(panel_.budget_mib * 1024 * 1024);
      apply_settings(true);
    }
    if (edits.reset) orbit_.reset(), camera_moved();
    if (edits.screenshot) key("p");
    if (edits.save_scene) key("s");
  } else {
    ImGui::EndFrame();
    ImGui::NewFrame();
  }
  presenter_->present();
  ++frames_;
  if (log_) {
    char line[512];
    const StreamProgress& p = f.progress;
    std::snprintf(line, sizeof line,
                  "{\"frame\": %llu, \"t\": %.4f, \"frame_ms\": %.2f, \"render_ms\": %.2f, \"scale\": %u, \"width\": %u, "
                  "\"height\": %u, \"moving\": %s, \"refined\": %s, \"level\": %u, \"bytes_resident\": %llu, "
                  "\"bricks_pending\": %llu, \"bricks_resident\": %llu, \"blocks_fine\": %llu, \"blocks_coarse\": %llu, "
                  "\"rss_bytes\": %llu, \"since_process_start_ms\": %.0f}",
                  (unsigned long long)frames_, seconds_since(start_), interval, f.render_ms, shown_scale_, f.width,
                  f.height, move ? "true" : "false", refined_ ? "true" : "false", f.level,
                  (unsigned long long)f.bytes_resident, (unsigned long long)p.bricks_pending,
                  (unsigned long long)p.bricks_resident, (unsigned long long)p.blocks_fine,
                  (unsigned long long)p.blocks_coarse, (unsigned long long)rss_bytes(), app::ms_since_process_start());
    log_line(line);
  }
}

void Viewer::screenshot(const std::string& path) {
  const ImageRGBA image = render_full();
  write_png(image, path);
  std::printf("screenshot %s (%ux%u, %s)\n", path.c_str(), image.width, image.height,
              refined_ ? "refined" : "still streaming: bricks pending");
  std::fflush(stdout);
}

void Viewer::save_scene(const std::string& path) {
  app::Scene s = scene_;
  s.camera = current_camera();
  s.settings.width = presenter_->width(), s.settings.height = presenter_->height();
  if (!s.settings.effects.transfer_2d) s.tf = tf_.build();
  app::write_text_file(path, app::scene_json(s).dump(2) + "\n");
  std::printf("scene %s\n", path.c_str());
  std::fflush(stdout);
}

}  // namespace

void run_viewer(app::Scene scene, const ViewOptions& options) {
  Viewer viewer(std::move(scene), options);
  viewer.run();
}

}  // namespace sparsecast::view
