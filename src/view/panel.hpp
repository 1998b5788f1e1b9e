#pragma once
// The viewer's panel (ImGui): the transfer-function editor over the volume's histogram, colour
// maps, quality and effects, the budget, and live figures. It edits the values it is given and
// says what changed; the viewer applies the changes.
#include <cstdint>
#include <string>
#include <vector>

#include "core/render_settings.hpp"
#include "stream/volume_stream.hpp"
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
  TfModel* tf = nullptr;
  RenderSettings* settings = nullptr;
  std::vector<double> histogram;  // log counts over [range lo, range hi], normalised to a max of 1
  double budget_mib = 0;          // sparse: the budget being edited
  bool sparse = false, has_tf2d = false;
  int dragging = -1;              // the control point being dragged
  std::string message;            // the last error or note, shown at the bottom
  LiveFigures live;
};

struct PanelEdits {
  bool tf = false, tf_released = false;  // points moved (still dragging / done)
  bool settings = false, budget = false, reset = false, screenshot = false, save_scene = false;
};

// The panel docked at the window's left edge: width x height pixels, full height (it scrolls when
// its sections are taller than the window).
PanelEdits draw_panel(PanelState& state, float width, float height);

}  // namespace sparsecast::view
