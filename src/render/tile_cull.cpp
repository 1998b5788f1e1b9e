#include "render/tile_cull.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/vec.hpp"

// Screen-space tile culling (tile_cull.hpp). The box's 8 corners are projected with the camera
// generateRay uses (shaders/raycast_common.glsl, the same float parameters, in double here):
//   perspective:  pixel ndc (x, y) has the ray eye + s (F + x R + y U), s >= 0;
//   orthographic: the ray eye + x R + y U + s F.
// Writing a point P as P - eye = a F + b R + c U (M = [F R U], (a, b, c) = M^-1 (P - eye)), the
// ray of ndc (x, y) passes through P iff (x, y) = (b / a, c / a) with a > 0 (perspective), or
// (x, y) = (b, c) (orthographic). The box is convex, and where every corner has a > 0 (the box
// wholly in front of the eye) the perspective map is projective on it, so the set of ndc whose
// rays meet the box is the convex hull of the corners' images, exactly as in orthographic views
// (where rays start at s = 0 the shader takes less, never more). A box reaching to or behind the
// eye's plane (the eye inside it or beside it) is not culled: every tile is dispatched.
//
// Float margins. The shader forms the ray and runs the slab test in float; each of its
// operations errs by a few units of 2^-24 relative to the magnitudes involved (|eye|, |dims|,
// |F| + |R| + |U| and the ray's length to the box), so its hit decision is the exact decision for
// a ray displaced by far less than delta = 1e-4 (|eye| + |dims| + S + a_max S), S = |F| + |R| + |U|
// (1e-4 is ~1700 times 2^-24). A displacement of delta moves (b, c) by at most |row| delta (the
// rows of M^-1) and a by |row_a| delta, which is below a / 2 (required, else no culling), so the
// ndc move by at most 2 (|row_b| + |x| |row_a|) delta / a (perspective) or |row_b| delta
// (orthographic). The hull is tested against each tile enlarged by that margin plus one pixel
// (the pixel centres' own float ndc), so a tile left out holds only rays that miss in float too;
// the margin costs a few pixels (so at most a ring of tiles) around the box's outline.
namespace sparsecast {
namespace {

Vec3 d3(shader::vec3 v) { return {double(v.x), double(v.y), double(v.z)}; }

struct P2 {
  double x, y;
};

// Andrew's monotone chain: the convex hull, counter-clockwise, without repeated points.
std::vector<P2> convex_hull(std::vector<P2> p) {
  std::sort(p.begin(), p.end(), [](P2 a, P2 b) { return a.x < b.x || (a.x == b.x && a.y < b.y); });
  p.erase(std::unique(p.begin(), p.end(), [](P2 a, P2 b) { return a.x == b.x && a.y == b.y; }), p.end());
  if (p.size() < 3) return p;
  const auto turn = [](P2 o, P2 a, P2 b) { return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x); };
  std::vector<P2> h(2 * p.size());
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && turn(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && turn(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;
}

// The x extent of the convex polygon `h` within the band lo <= y <= hi (false: it misses the band).
bool band_extent(const std::vector<P2>& h, double lo, double hi, double& x0, double& x1) {
  x0 = INFINITY, x1 = -INFINITY;
  const auto take = [&](double x) { x0 = std::min(x0, x), x1 = std::max(x1, x); };
  for (size_t i = 0; i < h.size(); ++i) {
    const P2 p = h[i], q = h[(i + 1) % h.size()];
    if (p.y >= lo && p.y <= hi) take(p.x);
    for (const double y : {lo, hi})
      if (p.y != q.y && (p.y - y) * (q.y - y) <= 0) take(p.x + (y - p.y) * (q.x - p.x) / (q.y - p.y));
  }
  return x0 <= x1;
}

}  // namespace

TileCull cull_tiles(const shader::RayCastParams& params, unsigned width, unsigned height) {
  TileCull out;
  const unsigned lx = shader::kRayCastLocalSizeX, ly = shader::kRayCastLocalSizeY;
  out.tiles_x = (width + lx - 1) / lx, out.tiles_y = (height + ly - 1) / ly;
  const bool ortho = (params.flags & shader::kFlagOrthographic) != 0u;
  const Vec3 eye = d3(params.eye), f = d3(params.forward), r = d3(params.right), u = d3(params.up), dims = d3(params.dims);
  const double det = dot(f, cross(r, u));
  const double scale = length(f) * length(r) * length(u);
  if (!(std::abs(det) > 1e-9 * scale) || !std::isfinite(det)) return out;
  const Vec3 row_a = cross(r, u) * (1.0 / det), row_b = cross(u, f) * (1.0 / det), row_c = cross(f, r) * (1.0 / det);

  std::array<Vec3, 8> q;  // (a, b, c) of each corner
  double a_min = INFINITY, a_max = 0, a_max_signed = -INFINITY;
  for (int k = 0; k < 8; ++k) {
    const Vec3 corner{k & 1 ? dims.x : 0.0, k & 2 ? dims.y : 0.0, k & 4 ? dims.z : 0.0};
    const Vec3 d = corner - eye;
    q[k] = {dot(row_a, d), dot(row_b, d), dot(row_c, d)};
    a_min = std::min(a_min, q[k].x), a_max = std::max(a_max, std::abs(q[k].x)), a_max_signed = std::max(a_max_signed, q[k].x);
  }
  const double s = length(f) + length(r) + length(u);
  const double delta = 1e-4 * (length(eye) + length(dims) + s + a_max * s);
  if (!std::isfinite(delta)) return out;
  double mx = length(row_b) * delta, my = length(row_c) * delta;  // orthographic
  std::vector<P2> corners(8);
  if (ortho) {
    for (int k = 0; k < 8; ++k) corners[k] = {q[k].y, q[k].z};
  } else {
    // Every point of a perspective ray has a = s >= 0: a box wholly behind the eye's plane meets none.
    if (a_max_signed < -2.0 * length(row_a) * delta) {
      out.all = false;
      return out;
    }
    if (!(a_min > 2.0 * length(row_a) * delta)) return out;  // the box reaches the eye's plane
    double x_abs = 0, y_abs = 0;
    for (int k = 0; k < 8; ++k) {
      corners[k] = {q[k].y / q[k].x, q[k].z / q[k].x};
      x_abs = std::max(x_abs, std::abs(corners[k].x)), y_abs = std::max(y_abs, std::abs(corners[k].y));
    }
    mx = 2.0 * (length(row_b) + x_abs * length(row_a)) * delta / a_min;
    my = 2.0 * (length(row_c) + y_abs * length(row_a)) * delta / a_min;
  }
  // ndc -> pixel coordinates of pixel centres: x = 2 (px + .5) / W - 1, y = 1 - 2 (py + .5) / H.
  const double w = params.image_size.x, h = params.image_size.y;
  for (P2& c : corners) {
    c = {(c.x + 1.0) * 0.5 * w - 0.5, (1.0 - c.y) * 0.5 * h - 0.5};
    if (!std::isfinite(c.x) || !std::isfinite(c.y)) return TileCull{true, {}, out.tiles_x, out.tiles_y};
  }
  const double margin_x = mx * 0.5 * w + 1.0, margin_y = my * 0.5 * h + 1.0;  // + one pixel
  const std::vector<P2> hull = convex_hull(corners);

  out.all = false;
  for (uint32_t ty = 0; ty < out.tiles_y; ++ty) {
    const double y0 = double(params.tile_y) + ly * ty;
    const double y1 = std::min(y0 + ly - 1, h - 1);
    double x0, x1;
    if (!band_extent(hull, y0 - margin_y, y1 + margin_y, x0, x1)) continue;
    x0 -= margin_x, x1 += margin_x;
    for (uint32_t tx = 0; tx < out.tiles_x; ++tx) {
      const double p0 = double(params.tile_x) + lx * tx;
      const double p1 = std::min(p0 + lx - 1, w - 1);
      if (p1 >= x0 && p0 <= x1) out.tiles.push_back(tx | ty << 16);
    }
  }
  if (out.tiles.size() == size_t(out.tiles_x) * out.tiles_y) out.all = true, out.tiles.clear();
  return out;
}

std::vector<uint32_t> all_tiles(uint32_t tiles_x, uint32_t tiles_y) {
  std::vector<uint32_t> tiles;
  tiles.reserve(size_t(tiles_x) * tiles_y);
  for (uint32_t ty = 0; ty < tiles_y; ++ty)
    for (uint32_t tx = 0; tx < tiles_x; ++tx) tiles.push_back(tx | ty << 16);
  return tiles;
}

void deal_tiles(std::vector<uint32_t>& tiles, unsigned threads) {
  if (threads < 2) return;
  // Stable: each run keeps the list's own (row) order.
  std::stable_sort(tiles.begin(), tiles.end(),
                   [threads](uint32_t a, uint32_t b) { return (a >> 16) % threads < (b >> 16) % threads; });
}

}  // namespace sparsecast
