#pragma once
// Clipping (issue 28 item 6): a box and up to kMaxClipPlanes half-spaces in world units (the
// camera's world: voxels times spacing, the volume spanning [0, extent]; the file's origin is not
// applied, as for --eye and --at). A ray samples only where it is inside all of them. Clipping
// restricts each ray's sample indices to the clipped extent; the sample positions stay on the
// unclipped ray's grid (Eqn 4, position from the global index), so a ray the clip does not cut is
// sampled exactly as without clipping. The GPU twin is shaders/raycast_clip.glsl.
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/vec.hpp"

namespace sparsecast {

constexpr unsigned kMaxClipPlanes = 6;  // = shader::kMaxClipPlanes

// Per axis [lo, hi], lo < hi, world units.
using ClipBox = std::array<std::array<double, 2>, 3>;

// The half-space of points x with dot(normal, x - point) >= 0: the side the normal points to is
// kept (a plane whose normal points into the part you want to see).
struct ClipPlane {
  Vec3 point, normal;
  bool operator==(const ClipPlane& o) const {
    return point.x == o.point.x && point.y == o.point.y && point.z == o.point.z && normal.x == o.normal.x &&
           normal.y == o.normal.y && normal.z == o.normal.z;
  }
};

struct Clip {
  std::optional<ClipBox> box;
  std::vector<ClipPlane> planes;
  bool any() const { return box.has_value() || !planes.empty(); }
  bool operator==(const Clip&) const = default;
};

// Finite numbers, lo < hi per axis, non-zero normals, at most kMaxClipPlanes planes; throws Error
// with a one-line reason naming `where`.
void validate(const Clip& clip, const char* where = "clip");

// The clip in texel space (u = world / spacing): the box [lo, hi] per axis, and each plane as a
// unit normal m and offset w keeping dot(m, u) + w >= 0 (so that dot(m, u) + w is a distance in
// texels). No box: has_box false.
struct TexelClip {
  bool has_box = false;
  Vec3 lo, hi;
  std::vector<std::array<double, 4>> planes;  // m.x, m.y, m.z, w
};
TexelClip texel_clip(const Clip& clip, Vec3 spacing);

// The part [s_near, s_far] of the ray origin + s dir (texel space, s >= 0) inside the clip, as
// the shader's clipInterval(). False when it is empty or the ray misses it.
bool clip_interval(const TexelClip& clip, Vec3 origin, Vec3 dir, double& s_near, double& s_far);

// The samples [first, end) of a segment of n >= 1 samples, sample i at s_front + i (s_back -
// s_front) / (n - 1) (one sample at s_front when n = 1), whose s lies in [c_near, c_far]. A clip
// interval that holds the whole segment gives [0, n) by comparison, whatever the rounding.
void clip_sample_range(double s_front, double s_back, uint64_t n, double c_near, double c_far, uint64_t& first,
                       uint64_t& end);

}  // namespace sparsecast
