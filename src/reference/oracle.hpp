#pragma once
// The CPU oracle's internals (reference_raycaster.hpp is its interface): the sampling, table
// lookups and effects twins of the shaders, inline here; the ray marches of every blend mode in
// oracle_trace.cpp. Only src/reference includes this.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "core/clip.hpp"
#include "reference/reference_raycaster.hpp"
#include "shared_types.h"

namespace sparsecast::reference_detail {

struct Segment {
  Vec3 front, step;
  uint64_t count = 0;  // samples first .. count - 1 are taken (first = 0 without a clip)
  double step_length = 0;
  uint64_t first = 0;
  double s_front = 0, s_back = 0;  // the ray parameters of front and back
};

class Oracle {
 public:
  // `channels` (the volume's channels drawn, v first) and one table each in `lut`, one after another.
  Oracle(const DenseVolume& v, const std::vector<float>& lut, const ValueMapping& m,
         const RenderSettings& s, const ReferenceStandIn* stand_in, Vec3 spacing,
         std::vector<const DenseVolume*> channels = {})
      : volume_(v), lut_(lut), mapping_(m), settings_(s), channels_(std::move(channels)),
        dims_{double(v.info.dims[0]), double(v.info.dims[1]), double(v.info.dims[2])}, stand_in_(stand_in),
        clip_(texel_clip(s.clip, spacing)) {
    const Effects& e = settings_.effects;
    lights_ = effective_lights(e);
    for (Light& l : lights_) l.direction = normalize(l.direction);
    double table_max = 1.0;
    gradient_table_ = build_gradient_table(e, shader::kGradientLutSize, table_max);
    // |grad| in texel values per world unit -> data units per world unit -> table index.
    const double data_per_texel = m.scale * (m.hi - m.lo) / double(shader::kLutSize - 1);
    gradient_index_scale_ = double(shader::kGradientLutSize - 1) / table_max * data_per_texel;
    data_per_texel_ = data_per_texel;
    if (e.transfer_2d) lut_2d_ = build_transfer_2d_lut(e, m, shader::kLutSize);
    iso_position_ = iso_table_position(s.iso_value, m);
  }

  // Mirrors intersectVolume() in shaders/raycast_common.glsl; see the safety notes there.
  bool segment(Vec3 origin, Vec3 dir, Segment& seg) const {
    double s_near = 0.0, s_far = 3.0e38;
    for (int j = 0; j < 3; ++j) {
      if (std::fabs(dir[j]) < 1.0e-20) {
        if (origin[j] < 0.0 || origin[j] > dims_[j]) return false;
      } else {
        const double inv = 1.0 / dir[j];
        const double s0 = (0.0 - origin[j]) * inv;
        const double s1 = (dims_[j] - origin[j]) * inv;
        s_near = std::max(s_near, std::min(s0, s1));
        s_far = std::min(s_far, std::max(s0, s1));
      }
    }
    if (!(s_far > s_near)) return false;
    seg.s_front = s_near, seg.s_back = s_far;
    seg.front = origin + s_near * dir;
    const Vec3 span = (origin + s_far * dir) - seg.front;
    const double steps = max_component(dims_) * length(div(span, dims_)) * settings_.sampling;
    seg.count = steps > 0.0 ? uint64_t(std::ceil(steps)) : 0;
    if (seg.count >= 2) {
      seg.step = span / double(seg.count - 1);
      seg.step_length = length(seg.step);
    } else {
      seg.step = {0, 0, 0};
      seg.step_length = length(span);
    }
    return seg.count > 0;
  }

  // Mirrors clipSegment() in shaders/raycast_clip.glsl: the samples of `seg` inside the clip,
  // on the unclipped segment's grid.
  bool clip(Vec3 origin, Vec3 dir, Segment& seg) const {
    double c_near = 0, c_far = 0;
    if (!clip_interval(clip_, origin, dir, c_near, c_far)) return false;
    clip_sample_range(seg.s_front, seg.s_back, seg.count, c_near, c_far, seg.first, seg.count);
    return seg.count > seg.first;
  }

  double texel(const DenseVolume& v, int64_t x, int64_t y, int64_t z) const {
    return texel_value(v.info.type, v.raw(size_t(x), size_t(y), size_t(z)));
  }

  // The block of u on a B^3 grid: floor(u / B) clamped to the map, as blockOf() in the shader.
  static size_t block_index(Vec3 u, unsigned block, const Dims& map) {
    size_t index = 0;
    for (int a = 2; a >= 0; --a) {
      const uint32_t b = std::min(uint32_t(std::max(u[a], 0.0) / block), map[a] - 1);
      index = index * map[a] + b;
    }
    return index;
  }

  // Whether the sample at u comes from the coarse stand-in (its block's LOD map entry).
  bool coarse_at(Vec3 u) const {
    return stand_in_ && (*stand_in_->lod)[block_index(u, stand_in_->block, stand_in_->map)] != 0;
  }

  // The sample at u: the volume, or in a stand-in block the coarse level at u * scale.
  double sample(Vec3 u, bool coarse) const {
    return coarse ? trilinear(*stand_in_->coarse, u * stand_in_->scale) : trilinear(volume_, u);
  }

  double trilinear(const DenseVolume& v, Vec3 u) const {
    const Vec3 dims{double(v.info.dims[0]), double(v.info.dims[1]), double(v.info.dims[2])};
    int64_t i0[3], i1[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
      const double x = std::clamp(u[a] - 0.5, 0.0, dims[a] - 1.0);
      const double base = std::floor(x);
      f[a] = x - base;
      i0[a] = int64_t(base);
      i1[a] = std::min<int64_t>(i0[a] + 1, int64_t(dims[a]) - 1);
    }
    auto mix = [](double a, double b, double t) { return a * (1.0 - t) + b * t; };
    const double c00 = mix(texel(v, i0[0], i0[1], i0[2]), texel(v, i1[0], i0[1], i0[2]), f[0]);
    const double c10 = mix(texel(v, i0[0], i1[1], i0[2]), texel(v, i1[0], i1[1], i0[2]), f[0]);
    const double c01 = mix(texel(v, i0[0], i0[1], i1[2]), texel(v, i1[0], i0[1], i1[2]), f[0]);
    const double c11 = mix(texel(v, i0[0], i1[1], i1[2]), texel(v, i1[0], i1[1], i1[2]), f[0]);
    return mix(mix(c00, c10, f[1]), mix(c01, c11, f[1]), f[2]);
  }

  // Twins of shaders/raycast_effects.glsl (see the safety notes there).
  Vec3 gradient(Vec3 u, Vec3 spacing, bool coarse) const {
    const Vec3 ex{1, 0, 0}, ey{0, 1, 0}, ez{0, 0, 1};
    const DenseVolume& v = coarse ? *stand_in_->coarse : volume_;
    const Vec3 c = coarse ? u * stand_in_->scale : u;
    const Vec3 g{trilinear(v, c + ex) - trilinear(v, c - ex), trilinear(v, c + ey) - trilinear(v, c - ey),
                 trilinear(v, c + ez) - trilinear(v, c - ez)};
    return div(g * (0.5 * (coarse ? stand_in_->scale : 1.0)), spacing);
  }

  double gradient_factor(double magnitude) const {
    const unsigned n = shader::kGradientLutSize;
    const double x = std::clamp(magnitude * gradient_index_scale_, 0.0, double(n - 1));
    const unsigned k = std::min(unsigned(x), n - 2);
    return gradient_table_[k] * (1.0 - (x - k)) + gradient_table_[k + 1] * (x - k);
  }

  void shade(double rgba[4], Vec3 g, Vec3 towards_eye) const {
    const Effects& e = settings_.effects;
    double lit[3] = {e.ambient, e.ambient, e.ambient}, highlight[3] = {0, 0, 0};
    const double len = length(g);
    const double largest = std::max({std::fabs(g.x), std::fabs(g.y), std::fabs(g.z)});
    // The shader's rule: no normal below 1e-30 (largest component) or beyond the float range.
    if (!(largest > 1e-30) || largest > double(std::numeric_limits<float>::max())) {
      for (const Light& l : lights_)
        for (int c = 0; c < 3; ++c) lit[c] += e.diffuse * l.colour[c];
    } else {
      Vec3 n = g / len;
      if (dot(n, towards_eye) < 0) n = n * -1.0;
      for (const Light& l : lights_) {
        const Vec3 to_light = l.headlight ? towards_eye : l.direction;
        const double ndl = std::max(dot(n, to_light), 0.0);
        const Vec3 h = to_light + towards_eye;
        const double hl = length(h);
        const double spec = hl > 1e-6 ? e.specular * std::pow(std::max(dot(n, h) / hl, 0.0), e.shininess) : 0.0;
        for (int c = 0; c < 3; ++c) lit[c] += e.diffuse * ndl * l.colour[c], highlight[c] += spec * l.colour[c];
      }
    }
    for (int c = 0; c < 3; ++c) rgba[c] = rgba[c] * lit[c] + highlight[c];
  }

  // lookupTransfer2D(): rows mixed linearly in the magnitude (data units per world unit).
  void lookup_2d(double value, double magnitude, double rgba[4]) const {
    const std::vector<double>& g = settings_.effects.transfer_2d_gradients;
    const size_t rows = g.size();
    size_t r = 0;
    while (r + 1 < rows && magnitude >= g[r + 1]) ++r;
    double a[4], b[4];
    row_lookup(r, value, a);
    if (r + 1 >= rows) {
      for (int c = 0; c < 4; ++c) rgba[c] = a[c];
      return;
    }
    row_lookup(r + 1, value, b);
    const double t = std::clamp((magnitude - g[r]) / (g[r + 1] - g[r]), 0.0, 1.0);
    for (int c = 0; c < 4; ++c) rgba[c] = a[c] * (1.0 - t) + b[c] * t;
  }

  // Value -> the table entry below it and the fraction towards the next (lookupTable's x and k).
  void table_position(double value, unsigned& k, double& t) const {
    const double x = std::clamp(value * mapping_.scale + mapping_.offset, 0.0, double(shader::kLutSize - 1));
    k = std::min(unsigned(x), shader::kLutSize - 2);
    t = x - k;
  }

  void row_lookup(size_t row, double value, double rgba[4]) const {
    unsigned k;
    double t;
    table_position(value, k, t);
    const float* table = &lut_2d_[row * 4 * shader::kLutSize];
    for (int c = 0; c < 4; ++c) rgba[c] = table[4 * k + c] * (1.0 - t) + table[4 * (k + 1) + c] * t;
  }

  void lookup(double value, double rgba[4], size_t row = 0) const {
    unsigned k;
    double t;
    table_position(value, k, t);
    const float* table = &lut_[row * 4 * shader::kLutSize];
    for (int c = 0; c < 4; ++c)
      rgba[c] = table[4 * k + c] * (1.0 - t) + table[4 * (k + 1) + c] * t;
  }

  // MinIp (lookupTransparency in raycast_common.glsl): (rgb, t = 1 - alpha) interpolated from
  // the entries' 1 - alpha.
  void lookup_transparency(double value, double t[4], size_t row) const {
    unsigned k;
    double f;
    table_position(value, k, f);
    const float* table = &lut_[row * 4 * shader::kLutSize];
    for (int c = 0; c < 3; ++c) t[c] = table[4 * k + c] * (1.0 - f) + table[4 * (k + 1) + c] * f;
    t[3] = (1.0 - double(table[4 * k + 3])) * (1.0 - f) + (1.0 - double(table[4 * (k + 1) + 3])) * f;
  }
  // minIpStart(): the last entry's colour, t = 0.
  std::array<double, 4> minip_start(size_t row) const {
    const float* e = &lut_[row * 4 * shader::kLutSize + 4 * (shader::kLutSize - 1)];
    return {e[0], e[1], e[2], 0.0};
  }


  // Several channels: the twin of blendChannels() in shaders/raycast_channels.glsl (the formulas
  // are there). Returns false at early ray termination.
  bool blend_channels(Vec3 u, double step_length, double out[4], std::vector<std::array<double, 4>>& maxima,
                      uint64_t& samples) const;
  // Returns the pixel's premultiplied RGBA; adds the samples taken to `samples`.
  void trace(uint32_t px, uint32_t py, Vec3 origin, Vec3 dir, Vec3 spacing, double out[4], uint64_t& samples,
             const ReferenceOccupancy* occupancy = nullptr, uint64_t* in_occupied = nullptr) const;
  // The twin of the iso path (raycast.comp, isoSurface in raycast_iso.glsl): the first sample at
  // or above the iso value, the crossing refined by kIsoBisections halvings, the table's colour
  // at the value shaded, opaque. Here every midpoint is read (the shader decides those in blocks
  // the maps mark empty without a read: the same answer).
  void trace_iso(const Segment& seg, Vec3 spacing, Vec3 towards_eye, double out[4], uint64_t& samples,
                 const ReferenceOccupancy* occupancy, uint64_t* in_occupied) const;

 private:
  const DenseVolume& volume_;
  const std::vector<float>& lut_;
  ValueMapping mapping_;
  RenderSettings settings_;
  std::vector<const DenseVolume*> channels_;  // more than one: the channels drawn
  Vec3 dims_;
  const ReferenceStandIn* stand_in_;
  std::vector<Light> lights_;
  std::vector<float> gradient_table_;
  double gradient_index_scale_ = 0, data_per_texel_ = 0;
  std::vector<float> lut_2d_;
  double iso_position_ = 0;  // Iso: the value's table position
  TexelClip clip_;
};

}  // namespace sparsecast::reference_detail
