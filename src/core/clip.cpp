#include "core/clip.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "util/error.hpp"

namespace sparsecast {

void validate(const Clip& clip, const char* where) {
  const std::string w(where);
  if (clip.box) {
    static const char* const kAxis[] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
      const auto [lo, hi] = (*clip.box)[a];
      if (!std::isfinite(lo) || !std::isfinite(hi)) throw Error(w + " box: " + kAxis[a] + " bounds must be finite");
      if (!(lo < hi))
        throw Error(w + " box is empty along " + kAxis[a] + ": need lo < hi, got " + std::to_string(lo) + ":" +
                    std::to_string(hi));
    }
  }
  if (clip.planes.size() > kMaxClipPlanes)
    throw Error(w + ": at most " + std::to_string(kMaxClipPlanes) + " clip planes, got " +
                std::to_string(clip.planes.size()));
  for (size_t i = 0; i < clip.planes.size(); ++i) {
    const ClipPlane& p = clip.planes[i];
    const std::string pw = w + " plane " + std::to_string(i);
    if (!is_finite(p.point) || !is_finite(p.normal)) throw Error(pw + ": point and normal must be finite");
    // The normal is scaled by its largest component before its length is taken (texel_clip), so
    // any finite non-zero normal, however small or large, gives a unit normal.
    if (p.normal.x == 0 && p.normal.y == 0 && p.normal.z == 0) throw Error(pw + ": the normal must not be zero");
  }
}

TexelClip texel_clip(const Clip& clip, Vec3 spacing) {
  TexelClip t;
  if (clip.box) {
    t.has_box = true;
    for (int a = 0; a < 3; ++a) {
      t.lo[a] = (*clip.box)[a][0] / spacing[a];
      t.hi[a] = (*clip.box)[a][1] / spacing[a];
    }
  }
  for (const ClipPlane& p : clip.planes) {
    // dot(n, x - p) >= 0 with x = u * spacing: dot(n * spacing, u) - dot(n, p) >= 0. Scaled by a
    // positive factor (the largest component first, against overflow of the squares), the same
    // half-space with a unit normal.
    const Vec3 m = mul(p.normal, spacing);
    const double largest = std::max({std::fabs(m.x), std::fabs(m.y), std::fabs(m.z)});
    const Vec3 ms = m / largest;
    const double len = length(ms);
    const Vec3 unit = ms / len;
    const double w = -dot(p.normal / largest, p.point) / len;
    t.planes.push_back({unit.x, unit.y, unit.z, w});
  }
  return t;
}

bool clip_interval(const TexelClip& clip, Vec3 origin, Vec3 dir, double& s_near, double& s_far) {
  s_near = 0.0;
  s_far = 3.0e38;
  if (clip.has_box) {
    // intersectVolume's slab test with the box's faces (the same expressions: a face the box
    // shares with the volume gives the same s).
    for (int j = 0; j < 3; ++j) {
      if (std::fabs(dir[j]) < 1.0e-20) {
        if (origin[j] < clip.lo[j] || origin[j] > clip.hi[j]) return false;
      } else {
        const double inv = 1.0 / dir[j];
        const double s0 = (clip.lo[j] - origin[j]) * inv;
        const double s1 = (clip.hi[j] - origin[j]) * inv;
        s_near = std::max(s_near, std::min(s0, s1));
        s_far = std::min(s_far, std::max(s0, s1));
      }
    }
  }
  for (const auto& p : clip.planes) {
    const Vec3 m{p[0], p[1], p[2]};
    const double a = dot(m, origin) + p[3];  // signed distance of the origin (texels)
    const double b = dot(m, dir);            // its rate along the ray (|b| <= 1)
    if (std::fabs(b) < 1.0e-20) {
      if (a < 0.0) return false;  // parallel, outside
      continue;                   // parallel, inside everywhere
    }
    const double s = -a / b;
    if (b > 0.0) s_near = std::max(s_near, s);
    else s_far = std::min(s_far, s);
  }
  return s_far >= s_near;
}

void clip_sample_range(double s_front, double s_back, uint64_t n, double c_near, double c_far, uint64_t& first,
                       uint64_t& end) {
  if (n < 2) {
    const bool inside = c_near <= s_front && s_front <= c_far;
    first = 0, end = inside ? n : 0;
    return;
  }
  // Sample i lies at s_front + i (s_back - s_front) / (n - 1): the first index at or after
  // c_near and the last at or before c_far. The quotients are at most n - 1 within the segment
  // and clamped to [0, n] before the conversion.
  const double scale = double(n - 1) / (s_back - s_front);
  const double last = double(n);
  first = c_near <= s_front ? 0 : uint64_t(std::clamp(std::ceil((c_near - s_front) * scale), 0.0, last));
  end = c_far >= s_back ? n : uint64_t(std::clamp(std::floor((c_far - s_front) * scale) + 1.0, 0.0, last));
  if (c_far < s_front) end = 0;
  if (end < first) end = first;
}

}  // namespace sparsecast
