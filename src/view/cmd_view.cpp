#include "view/cmd_view.hpp"

#include <memory>

#include "app/cli_common.hpp"
#include "scene/scene.hpp"
#include "scene/scene_options.hpp"
#include "util/error.hpp"
#include "view/replay.hpp"
#include "view/viewer.hpp"
#include "view/window.hpp"

namespace sparsecast::view {
namespace {

struct Options {
  SceneArgs scene;
  ViewOptions view;
  std::string window;
  const CLI::Option* exit_after = nullptr;
};

// --exit-after's largest value: about 11.6 days (a soak runs hours; nan and inf are not numbers of seconds).
constexpr double kMaxExitAfterS = 1e6;

void run(Options& o) {
  if (o.exit_after->count() > 0 && !(o.view.exit_after > 0 && o.view.exit_after <= kMaxExitAfterS))
    throw Error("--exit-after must be a positive number of seconds, at most 1e6");
  if (!(o.view.target_ms > 0 && o.view.target_ms <= 10000)) throw Error("--target-ms must be in (0, 10000]");
  if (!o.view.replay.empty()) read_replay(o.view.replay);  // a bad replay fails before the device starts
  // The window's size: --window, else the image size (--size, or the scene's image), else 1024x768.
  SceneDesc defaults;
  defaults.width = 1024, defaults.height = 768;
  SceneDesc desc = o.scene.desc(defaults);
  if (!o.window.empty()) std::tie(desc.width, desc.height) = parse_image_size(o.window, "--window");
  // Before the volume is read: a window too large fails in milliseconds.
  check_window_size(*desc.width, *desc.height, o.window.empty() ? "the window (--size)" : "--window");
  Scene scene = load_scene(desc, {o.view.frames_log});
  // Every brick file streams: frames start from the stand-in and fill in while they are drawn.
  scene.progressive = 1;
  run_viewer(std::move(scene), o.view);
}

}  // namespace

void add_view_command(CLI::App& app) {
  auto o = std::make_shared<Options>();
  CLI::App* cmd = app.add_subcommand("view", "Interactive viewer: a window with the streaming renderer and a "
                                             "transfer-function editor (docs/viewer.md)");
  add_scene_options(*cmd, o->scene, "1024x768");
  cmd->add_option("--window", o->window, "Window size WxH (default: --size, the scene's image, or 1024x768)");
  cmd->add_option("--replay", o->view.replay, "Play timed input events from a JSON file (docs/viewer.md)");
  cmd->add_option("--frames-log", o->view.frames_log, "Write one JSON line per frame (time, resolution, residency)");
  o->exit_after = cmd->add_option("--exit-after", o->view.exit_after, "Exit (status 0) after this many seconds (at most 1e6)");
  cmd->add_option("--screenshot-prefix", o->view.screenshot_prefix,
                  "Where the p and s keys write PREFIX-N.png and PREFIX-N.json")->capture_default_str();
  cmd->add_option("--target-ms", o->view.target_ms,
                  "Ray-cast time per frame aimed at while moving (the resolution drops to keep it)")->capture_default_str();
  cmd->add_flag("!--no-panel", o->view.panel, "Hide the panel");
  cmd->callback([o] { run(*o); });
}

// `sparsecast view` in app's command table (main.cpp includes nothing from this room).
const app::CommandRegistration registration(add_view_command);

}  // namespace sparsecast::view
