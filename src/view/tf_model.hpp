#pragma once
// The viewer's transfer-function editor model, without a window (tested alone): opacity control
// points over the value axis and a colour map spread over a value window, merged into one
// TransferFunction (what `render --tf`, the scene file and the GPU table take).
#include <array>
#include <string>
#include <vector>

#include "core/transfer_function.hpp"

namespace sparsecast::view {

// The colour maps a ParaView user expects, by name; "scene" is the colours of the function the
// viewer started with.
const std::vector<std::string>& colormap_names();
// Colour of map `name` at t in [0, 1] (clamped); throws Error for an unknown name.
std::array<double, 3> colormap(const std::string& name, double t);

class TfModel {
 public:
  struct OpacityPoint {
    double value, alpha;
  };
  // From the function the scene gave: its opacities become the control points, its colours the
  // "scene" map; the value window is [lo, hi] (the table's range).
  TfModel(const TransferFunction& start, double lo, double hi);

  const std::vector<OpacityPoint>& points() const { return points_; }
  // Adds a point (kept sorted by value); returns its index.
  size_t add(double value, double alpha);
  // Moves point i (the value clamped between its neighbours, so the order never changes, alpha to
  // [0, 1]).
  void move(size_t i, double value, double alpha);
  // Removes point i; the last two points stay (a function needs an end on each side).
  bool remove(size_t i);
  void set_points(std::vector<OpacityPoint> points);  // sorted here; alphas clamped

  const std::string& colormap_name() const { return colormap_; }
  void set_colormap(const std::string& name);  // throws Error for an unknown name
  double window_lo() const { return lo_; }
  double window_hi() const { return hi_; }
  void set_window(double lo, double hi);  // the colour map's value range (lo < hi)
  double range_lo() const { return range_lo_; }
  double range_hi() const { return range_hi_; }

  // The merged function: a point at every opacity point and at 33 colour stops over the window
  // (or the scene function's points), each with the map's colour and the opacity curve's alpha
  // there. Deterministic: the same model gives the same points, bit for bit.
  TransferFunction build() const;
  double alpha_at(double value) const;  // the opacity curve (linear, clamped to its ends)
  std::array<double, 3> colour_at(double value) const;

 private:
  std::vector<OpacityPoint> points_;
  TransferFunction scene_colours_;
  std::string colormap_ = "scene";
  double lo_, hi_, range_lo_, range_hi_;
};

}  // namespace sparsecast::view
