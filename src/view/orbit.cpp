#include "view/orbit.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sparsecast::view {
namespace {

// Rodrigues: v turned by `angle` radians about the unit axis k.
Vec3 turn(Vec3 v, Vec3 k, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return v * c + cross(k, v) * s + k * (dot(k, v) * (1 - c));
}

// The view's orthonormal right and up for the camera (make_view_rays' construction).
void frame(const Camera& c, Vec3& forward, Vec3& right, Vec3& up) {
  forward = normalize(c.at - c.eye);
  right = normalize(cross(forward, normalize(c.up)));
  up = cross(right, forward);
}

}  // namespace

Orbit::Orbit(const Camera& home, Vec3 extent) : home_(home), camera_(home), extent_(extent) {}

void Orbit::rotate(double dx, double dy, double height) {
  if (!(height > 0)) return;
  Vec3 forward, right, up;
  frame(camera_, forward, right, up);
  const double per_pixel = std::numbers::pi / height;
  // Turning the eye about `up` by -dx moves the scene with the cursor (drag right: the volume's
  // front turns right); about `right` by dy the same vertically. The up vector follows both.
  Vec3 offset = camera_.eye - camera_.at;
  const double yaw = -dx * per_pixel, pitch = dy * per_pixel;
  offset = turn(offset, up, yaw);
  right = turn(right, up, yaw);
  offset = turn(offset, right, pitch);
  up = turn(up, right, pitch);
  camera_.eye = camera_.at + offset;
  camera_.up = up;
}

void Orbit::pan(double dx, double dy, double height) {
  if (!(height > 0)) return;
  Vec3 forward, right, up;
  frame(camera_, forward, right, up);
  // World units per pixel at the target's depth: the view's height there over the pixels.
  const double distance = length(camera_.at - camera_.eye);
  const double world_height = camera_.ortho ? camera_.ortho_height
                                            : 2 * distance * std::tan(0.5 * camera_.fov_deg * std::numbers::pi / 180);
  const double s = world_height / height;
  // Screen y grows downwards, the view's up upwards.
  const Vec3 move = right * (-dx * s) + up * (dy * s);
  camera_.eye = camera_.eye + move;
  camera_.at = camera_.at + move;
}

void Orbit::zoom(double steps) {
  const double f = std::pow(0.9, steps);
  if (camera_.ortho) {
    camera_.ortho_height = std::clamp(camera_.ortho_height * f, 1e-6, 1e9);
    return;
  }
  // Not closer than a thousandth of the volume's diagonal (the eye never reaches the target, so
  // the view direction stays defined), not farther than a thousand diagonals.
  const double diagonal = std::max(length(extent_), 1e-9);
  const Vec3 offset = camera_.eye - camera_.at;
  const double d = std::clamp(length(offset) * f, 1e-3 * diagonal, 1e3 * diagonal);
  camera_.eye = camera_.at + normalize(offset) * d;
}

void Orbit::axis(const std::string& name, unsigned width, unsigned height) {
  camera_ = axis_view(name, extent_, width, height);
}

}  // namespace sparsecast::view
