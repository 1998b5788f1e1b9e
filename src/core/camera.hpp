#pragma once
#include <optional>
#include <string>

#include "core/vec.hpp"

namespace sparsecast {

// A camera in world coordinates (voxel units times spacing; the volume spans [0, extent]).
struct Camera {
  Vec3 eye;
  Vec3 at;
  Vec3 up{0, -1, 0};
  double fov_deg = 30.0;      // vertical field of view (perspective)
  bool ortho = false;
  double ortho_height = 0.0;  // world height of the orthographic view
};

// Ray-generation parameters in texel space (u = world / spacing), as the shader and the CPU
// oracle consume them: pixel (px, py) has ndc = (2 (px + .5) / W - 1, 1 - 2 (py + .5) / H);
// perspective rays start at `eye` with direction forward + ndc.x right + ndc.y up, orthographic
// rays start at eye + ndc.x right + ndc.y up with direction `forward`.
struct ViewRays {
  Vec3 eye, forward, right, up;
  bool ortho = false;
  Vec3 spacing{1, 1, 1};  // world size of a texel: shading turns texel-space vectors into world ones
};

// Orthographic view along an axis ("+x", "-x", "+y", "-y", "+z", "-z") that fits the volume's
// extent across the view into the image (the paper's benchmark setup). Views along z have
// image-up = -y, so that +z shows slice z = 0 as an image with row 0 at y = 0; views along x or y
// have image-up = +z.
Camera axis_view(const std::string& axis, Vec3 extent, unsigned width, unsigned height);

// Perspective three-quarter view that shows the whole volume.
Camera default_view(Vec3 extent);

// Validates the camera (finite, eye != at, up not parallel to the view direction, 0 < fov < 180,
// ortho height > 0) and builds the texel-space rays. Throws Error with a one-line reason.
ViewRays make_view_rays(const Camera& camera, Vec3 spacing, unsigned width, unsigned height);

}  // namespace sparsecast
