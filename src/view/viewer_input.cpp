// The viewer's input: the window's callbacks, the replay's handlers (the same functions), keys,
// screenshots and saved scenes.
#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <random>

#include "app/report.hpp"
#include "scene/scene_desc.hpp"
#include "util/error.hpp"
#include "view/viewer_impl.hpp"

namespace sparsecast::view {

// Installed before ImGui's (ImGuiLayer chains to these: ImGui sees every event too). Nothing here
// throws: keys that write files are queued and handled between frames (handle_queued_keys),
// because an exception must not unwind through GLFW's C code.
void Viewer::install_callbacks() {
  GLFWwindow* w = window_.handle();
  glfwSetWindowUserPointer(w, this);
  glfwSetMouseButtonCallback(w, [](GLFWwindow* w, int button, int action, int mods) {
    Viewer* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    double x, y;
    glfwGetCursorPos(w, &x, &y);
    const int b = button == GLFW_MOUSE_BUTTON_LEFT ? 0 : button == GLFW_MOUSE_BUTTON_RIGHT ? 1 : 2;
    if (action == GLFW_PRESS && !(v->presenter_ && v->presenter_->imgui().wants_mouse()))
      v->press(b, x, y, mods & GLFW_MOD_SHIFT);
    if (action == GLFW_RELEASE) v->release();
  });
  glfwSetCursorPosCallback(w, [](GLFWwindow* w, double x, double y) {
    static_cast<Viewer*>(glfwGetWindowUserPointer(w))->move(x, y);
  });
  glfwSetScrollCallback(w, [](GLFWwindow* w, double, double dy) {
    Viewer* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    if (!(v->presenter_ && v->presenter_->imgui().wants_mouse())) v->wheel(dy);
  });
  glfwSetKeyCallback(w, [](GLFWwindow* w, int key, int, int action, int mods) {
    Viewer* v = static_cast<Viewer*>(glfwGetWindowUserPointer(w));
    if (action != GLFW_PRESS || (v->presenter_ && v->presenter_->imgui().wants_keyboard())) return;
    const bool shift = mods & GLFW_MOD_SHIFT;
    if (key == GLFW_KEY_ESCAPE) v->keys_.push_back("escape");
    else if (key >= GLFW_KEY_A && key <= GLFW_KEY_Z)
      v->keys_.push_back(std::string(1, char((shift ? 'A' : 'a') + (key - GLFW_KEY_A))));
  });
}

void Viewer::handle_queued_keys() {
  std::vector<std::string> keys;
  keys.swap(keys_);
  for (const std::string& k : keys) {
    try {
      key(k);
    } catch (const Error& e) {  // a screenshot or scene that could not be written: said, not fatal
      panel_.message = e.what();
      std::fprintf(stderr, "sparsecast: warning: %s\n", e.what());
    }
  }
}

void Viewer::press(int button, double x, double y, bool shift) {
  drag_button_ = shift && button == 0 ? 2 : button;
  last_x_ = x, last_y_ = y;
}

void Viewer::move(double x, double y) {
  if (drag_button_ < 0) return;
  const double dx = x - last_x_, dy = y - last_y_;
  last_x_ = x, last_y_ = y;
  if (dx == 0 && dy == 0) return;
  const double h = std::max(1u, presenter_ ? presenter_->height() : 1u);
  if (drag_button_ == 0) orbit_.rotate(dx, dy, h);
  else if (drag_button_ == 2) orbit_.pan(dx, dy, h);
  else orbit_.zoom(-dy / 20.0);
  camera_moved();
}

void Viewer::camera_moved() {
  last_change_ = Clock::now();
  view_dirty_ = image_dirty_ = true;
  refined_ = counted_ = false;
}

void Viewer::drag(int button, double x, double y, int phase) {
  if (phase == 0) return press(button, x, y, false);
  move(x, y);
  if (phase == 2) release();
}

void Viewer::wheel(double steps) {
  orbit_.zoom(steps);
  camera_moved();
}

void Viewer::camera(const Camera& c) {
  Camera cam = c;
  cam.ortho = false;
  orbit_.set_camera(cam);
  camera_moved();
}

// Refined: the frame on screen is at full resolution, every planned brick is resident and nothing
// changed since it was drawn.
bool Viewer::refined() const { return refined_ && !image_dirty_ && !view_dirty_ && !tf_dirty_ && !moving(); }

void Viewer::mark(const std::string& name) {
  std::printf("mark %s\n", name.c_str());
  std::fflush(stdout);
  log_line(nlohmann::json{{"mark", name}, {"t", seconds_since(start_)}}.dump());
}

void Viewer::window(const ReplayEvent& e) {
  if (e.kind == ReplayEvent::Kind::Resize) {
    check_window_size(e.width, e.height, "replay: resize", max_side_);  // the file checked the cap, this the device
    window_.set_size(e.width, e.height);
  }
  // A replayed minimise holds the viewer minimised until a replayed restore, whether or not a
  // window manager iconifies the window (Xvfb has none, and the window stayed up: a wait after it
  // was satisfied by frames the replay meant not to be drawn).
  if (e.kind == ReplayEvent::Kind::Minimise) window_.iconify(true), replay_minimised_ = true;
  if (e.kind == ReplayEvent::Kind::Restore) window_.iconify(false), replay_minimised_ = false;
  if (e.kind == ReplayEvent::Kind::Close) window_.request_close();
}

void Viewer::key(const std::string& name) {
  const unsigned w = presenter_->area_width(), h = presenter_->height();
  if (name == "x" || name == "y" || name == "z") orbit_.axis("+" + name, w, h), camera_moved();
  else if (name == "X" || name == "Y" || name == "Z") orbit_.axis("-" + std::string(1, char(name[0] - 'A' + 'a')), w, h), camera_moved();
  else if (name == "r") orbit_.reset(), camera_moved();
  else if (name == "h") panel_shown_ = !panel_shown_;  // the next frame takes the new image area
  else if (name == "p") screenshot(opt_.screenshot_prefix + "-" + std::to_string(++shots_) + ".png");
  else if (name == "s") save_scene(opt_.screenshot_prefix + "-" + std::to_string(++shots_) + ".json");
  else if (name == "q" || name == "escape") window_.request_close();
}

void Viewer::tf(const ReplayEvent& e) {
  if (e.channel >= 0) apply_channel(ChannelEdit{.index = e.channel, .select = true});
  TfModel& model = editor();  // the selected channel's (several channels) or the volume's
  if (e.steps >= 0) {  // the soak's random edit: one point moved (draws in a fixed order: reproducible)
    std::mt19937 rng(uint32_t(e.steps));
    const auto& pts = model.points();
    const size_t i = std::uniform_int_distribution<size_t>(0, pts.size() - 1)(rng);
    const double dv = std::uniform_real_distribution<double>(-1, 1)(rng);
    const double da = std::uniform_real_distribution<double>(-1, 1)(rng);
    const double span = model.range_hi() - model.range_lo();
    model.move(i, pts[i].value + span * 0.05 * dv, pts[i].alpha + 0.2 * da);
  }
  if (!e.points.empty()) model.set_points(e.points);
  if (!e.text.empty()) model.set_colormap(e.text);
  if (e.window) model.set_window((*e.window)[0], (*e.window)[1]);
  apply_tf(true);
}

void Viewer::channel(const ReplayEvent& e) {
  ChannelEdit edit{.index = e.channel, .visible = e.visible, .gamma = e.gamma};
  if (e.color) edit.color = *e.color;
  if (e.window) edit.window = std::pair{(*e.window)[0], (*e.window)[1]};
  apply_channel(edit);
}

void Viewer::blend(BlendChoice blend) {
  set_blend(scene_.settings, blend);
  apply_settings(false);
}

void Viewer::clip(const std::optional<ClipBox>& box) {
  scene_.settings.clip.box = box;
  apply_settings(false);
}

void Viewer::screenshot(const std::string& path) {
  flush_tf();  // an edit still held back by the drag throttle is what the user sees next
  const ImageRGBA image = render_full();
  write_png(image, path);
  std::printf("screenshot %s (%ux%u, %s)\n", path.c_str(), image.width, image.height,
              refined() ? "refined" : "still streaming: bricks pending");
  std::fflush(stdout);
}

// The scene as drawn: the table drawn (scene_.tf), the camera, the window's size, and where the
// engine lowered the budget (lavapipe's mapping limit) the budget it used, so that `render
// --scene` plans the same bricks; the device that drew it.
void Viewer::save_scene(const std::string& path) {
  flush_tf();
  Scene s = scene_;
  s.camera = orbit_.camera();
  RenderSettings settings = scene_.settings;
  settings.width = presenter_->area_width(), settings.height = presenter_->height();
  if (gpu_->streams()) s.budget_bytes = gpu_->progress().budget_bytes;
  SceneDesc desc = describe(s, settings);
  // Several channels: every channel's look as the list holds it (colour x window x gamma, or the
  // edited table), hidden ones too; `render --scene` builds the same tables from them.
  if (channels_) desc.channels = channels_->describe();
  desc.device = gpu_->context.is_cpu_device() ? gpu::DevicePreference::Lavapipe : gpu::DevicePreference::Gpu;
  app::write_text_file(path, to_json(desc).dump(2) + "\n");
  std::printf("scene %s\n", path.c_str());
  std::fflush(stdout);
}

}  // namespace sparsecast::view
