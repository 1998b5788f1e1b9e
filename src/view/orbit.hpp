#pragma once
// The viewer's camera control, without a window (tested alone): a trackball around a target.
#include <string>

#include "core/camera.hpp"

namespace sparsecast::view {

class Orbit {
 public:
  // `home`: the camera that reset() returns to; `extent`: the volume's world extent (axis views).
  Orbit(const Camera& home, Vec3 extent);
  const Camera& camera() const { return camera_; }
  void set_camera(const Camera& c) { camera_ = c; }
  // A drag of (dx, dy) pixels in a viewport `height` pixels high: the eye turns around the target
  // about the view's up axis (dx) and its right axis (dy); a full height is 180 degrees. The up
  // vector turns with the eye, so dragging over a pole never flips the view.
  void rotate(double dx, double dy, double height);
  // Moves eye and target together so that the point under the cursor follows it (pixels).
  void pan(double dx, double dy, double height);
  // Wheel steps: each brings the eye 10 % closer (perspective) or shows 10 % less (orthographic).
  void zoom(double steps);
  void reset() { camera_ = home_; }
  // "+x" ... "-z" as `render --view` draws them (orthographic, fitting the volume).
  void axis(const std::string& name, unsigned width, unsigned height);

 private:
  Camera home_, camera_;
  Vec3 extent_;
};

}  // namespace sparsecast::view
