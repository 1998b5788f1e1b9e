#pragma once
// `sparsecast view`: the interactive viewer. A window shows the ray caster's frames while the
// streaming engine pages bricks; the panel edits the transfer function, quality and effects and
// shows what is resident. While the camera or the table moves, frames are drawn at a reduced
// resolution chosen to keep about `target_ms` per frame; when still, at full resolution with
// every planned brick (refined).
#include <string>

#include "scene/scene_renderer.hpp"

namespace sparsecast::view {

struct ViewOptions {
  std::string replay;                       // --replay EVENTS.json
  std::string frames_log;                   // --frames-log FILE (JSON lines, one per frame)
  std::string screenshot_prefix = "sparsecast-view";  // p / s keys: PREFIX-NNNN.png / .json
  double exit_after = 0;                    // --exit-after SECONDS (0: until closed)
  double target_ms = 35;                    // ray-cast time aimed at while moving
  bool panel = true;
};

// Opens the window and runs until it is closed, `q`/Escape, the replay's close or --exit-after.
// Throws Error with a one-line reason (no display, a lost surface, bad replay).
void run_viewer(Scene scene, const ViewOptions& options);

}  // namespace sparsecast::view
