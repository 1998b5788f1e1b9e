#pragma once
// The viewer's panel (ImGui): the channel list (several channels), the transfer-function editor
// over the volume's (the selected channel's) histogram, colour maps, the blend mode and clip box,
// quality and effects, the budget, and live figures. It edits the values it is given and
// says what changed; the viewer applies the changes.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/overlay.hpp"
#include "core/render_settings.hpp"
#include "stream/volume_stream.hpp"
#include "view/channel_list.hpp"
#include "view/tf_model.hpp"

namespace sparsecast::view {

struct LiveFigures {
  double frame_ms = 0, fps = 0, render_ms = 0;
  unsigned scale = 1;            // the last frame's resolution divisor (1: full)
  unsigned width = 0, height = 0;
  double samples_per_ray = -1;   // of the last refined frame (-1: not counted yet)
  bool refined = false, moving = false;
  bool sparse = false;
  StreamProgress progress;       // sparse only
  uint64_t bricks_needed = 0, bytes_dense = 0, bytes_resident = 0, budget_bytes = 0;
  uint32_t level = 0;
  std::string device, volume;
};

struct PanelState {
  TfModel* tf = nullptr;             // the editor's model (several channels: the selected channel's)
  RenderSettings* settings = nullptr;
  const ChannelList* channels = nullptr;  // several channels: the list (null for one channel)
  Vec3 extent{};                     // the volume's world extent: the clip box's sliders' range
  std::vector<double> histogram;  // log counts over [range lo, range hi], normalised to a max of 1
  double budget_mib = 0;          // sparse: the budget being edited
  bool sparse = false, has_tf2d = false;
  int dragging = -1;              // the control point being dragged
  bool editing = false;           // a widget is held (a window, gamma or clip slider dragged): frames as while moving
  std::string message;            // the last error or note, shown at the bottom
  LiveFigures live;
  // Overlays and keyframes (issue 33): the overlays drawn, the keyframes' times, whether the
  // timeline is playing, and the paths and frame count the buttons write to.
  OverlaySet overlays;
  std::vector<double> key_times;
  bool playing = false;
  char timeline_path[256] = "timeline.json";
  char movie_path[256] = "movie.mp4";
  int movie_frames = 0;  // 0: the timeline's span at movie_fps
  int movie_fps = 30;
};

struct PanelEdits {
  bool tf = false, tf_released = false;  // points moved (still dragging / done)
  bool settings = false, budget = false, reset = false, screenshot = false, save_scene = false;
  std::optional<ChannelEdit> channel;  // a channel shown, hidden, recoloured, ... (applied by the viewer)
  bool overlays = false;               // state.overlays changed
  bool key_add = false, play = false, save_timeline = false, write_movie = false;
  int key_remove = -1;                 // the keyframe removed
  int key_moved = -1;                  // the keyframe whose time was edited (to key_time)
  double key_time = 0;
};

// The panel docked at the window's left edge: width x height pixels, full height (it scrolls when
// its sections are taller than the window).
PanelEdits draw_panel(PanelState& state, float width, float height);

}  // namespace sparsecast::view
