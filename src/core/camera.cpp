#include "core/camera.hpp"

#include <cmath>
#include <numbers>

#include "util/error.hpp"

namespace sparsecast {

Camera axis_view(const std::string& axis, Vec3 extent, unsigned width, unsigned height) {
  if (axis.size() != 2 || (axis[0] != '+' && axis[0] != '-') ||
      (axis[1] != 'x' && axis[1] != 'y' && axis[1] != 'z'))
    throw Error("--view must be one of +x, -x, +y, -y, +z, -z (got '" + axis + "')");
  const int a = axis[1] - 'x';
  const double sign = axis[0] == '+' ? 1.0 : -1.0;
  Vec3 forward;
  forward[a] = sign;
  Camera cam;
  cam.ortho = true;
  cam.up = a == 2 ? Vec3{0, -1, 0} : Vec3{0, 0, 1};
  const Vec3 centre = extent * 0.5;
  cam.at = centre;
  cam.eye = centre - forward * extent[a];  // outside the volume, one extent before the centre
  const Vec3 right = cross(forward, cam.up);
  double across = 0, along_up = 0;
  for (int j = 0; j < 3; ++j) {
    across += std::fabs(right[j]) * extent[j];
    along_up += std::fabs(cam.up[j]) * extent[j];
  }
  const double aspect = double(width) / double(height);
  cam.ortho_height = std::fmax(along_up, across / aspect);
  return cam;
}

Camera default_view(Vec3 extent) {
  Camera cam;
  const Vec3 centre = extent * 0.5;
  const double radius = 0.5 * length(extent);
  cam.fov_deg = 30.0;
  const double distance = 1.05 * radius / std::sin(0.5 * cam.fov_deg * std::numbers::pi / 180.0);
  cam.at = centre;
  cam.eye = centre + normalize(Vec3{-0.45, -0.35, -1.0}) * distance;
  cam.up = {0, -1, 0};
  return cam;
}

ViewRays make_view_rays(const Camera& camera, Vec3 spacing, unsigned width, unsigned height) {
  if (width == 0 || height == 0) throw Error("image size must be at least 1x1");
  if (!is_finite(camera.eye) || !is_finite(camera.at) || !is_finite(camera.up))
    throw Error("camera eye, at and up must be finite");
  const Vec3 view = camera.at - camera.eye;
  const double distance = length(view);
  if (!(distance > 0) || !std::isfinite(distance))
    throw Error("camera eye and at must differ");
  if (distance > 1e12) throw Error("camera is absurdly far from its target (> 1e12)");
  const Vec3 forward = view / distance;
  if (!(length(camera.up) > 0)) throw Error("camera up vector must not be zero");
  const Vec3 side = cross(forward, normalize(camera.up));
  if (length(side) < 1e-6) throw Error("camera up vector is parallel to the view direction");
  const Vec3 right = normalize(side);
  const Vec3 up = cross(right, forward);
  const double aspect = double(width) / double(height);
  double half_height;
  if (camera.ortho) {
    if (!(camera.ortho_height > 0) || !std::isfinite(camera.ortho_height))
      throw Error("orthographic view height must be positive and finite");
    half_height = 0.5 * camera.ortho_height;
  } else {
    if (!(camera.fov_deg > 0 && camera.fov_deg < 180))
      throw Error("field of view must be in (0, 180) degrees");
    half_height = std::tan(0.5 * camera.fov_deg * std::numbers::pi / 180.0);
  }
  ViewRays rays;
  rays.ortho = camera.ortho;
  rays.spacing = spacing;
  rays.eye = div(camera.eye, spacing);
  rays.forward = div(forward, spacing);
  rays.right = div(right * (half_height * aspect), spacing);
  rays.up = div(up * half_height, spacing);
  return rays;
}

}  // namespace sparsecast
