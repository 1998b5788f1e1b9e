#include "reference/oracle.hpp"

#include <algorithm>
#include <cmath>

// The ray marches of the CPU oracle: every blend mode, several channels, the isosurface (the
// twins of raycast.comp, raycast_channels.glsl and raycast_iso.glsl).
namespace sparsecast::reference_detail {

bool Oracle::blend_channels(Vec3 u, double step_length, double out[4], std::vector<std::array<double, 4>>& maxima,
                    uint64_t& samples) const {
  const size_t n = channels_.size();
  std::vector<std::array<double, 4>> c(n);  // (rgb, a), or (rgb, t) for MinIp
  const BlendMode blend = settings_.blend;
  for (size_t k = 0; k < n; ++k) {
    const double value = trilinear(*channels_[k], u);
    if (blend == BlendMode::MinIp) lookup_transparency(value, c[k].data(), k);
    else lookup(value, c[k].data(), k);
  }
  samples += n;
  if (blend == BlendMode::MinIp) {
    bool clear = true;
    for (size_t k = 0; k < n; ++k) {
      const auto& t = c[k];
      if (t[3] > maxima[k][3]) maxima[k] = t;
      clear = clear && maxima[k][3] >= 1.0;
    }
    return !(settings_.early_ray_termination && clear);
  }
  if (blend == BlendMode::Mip) {
    bool saturated = true;
    for (size_t k = 0; k < n; ++k) {
      if (c[k][3] > maxima[k][3]) maxima[k] = {c[k][0] * c[k][3], c[k][1] * c[k][3], c[k][2] * c[k][3], c[k][3]};
      saturated = saturated && maxima[k][3] >= 1.0;
    }
    return !(settings_.early_ray_termination && saturated);
  }
  if (blend == BlendMode::Average || blend == BlendMode::Additive) {
    const double w = blend == BlendMode::Additive ? step_length : 1.0;
    for (size_t k = 0; k < n; ++k) {
      if (!(c[k][3] > 0.0)) continue;
      for (int j = 0; j < 3; ++j) out[j] += c[k][j] * c[k][3] * w;
      out[3] += c[k][3] * w;
    }
    return !(blend == BlendMode::Additive && settings_.early_ray_termination && out[0] >= 1.0 && out[1] >= 1.0 &&
             out[2] >= 1.0 && out[3] >= 1.0);
  }
  double transmitted = 1.0, alpha_sum = 0.0, colour[3] = {0, 0, 0};
  for (size_t k = 0; k < n; ++k) {
    if (!(c[k][3] > 0.0)) continue;
    const double a = 1.0 - std::pow(std::max(1.0 - c[k][3], 1.0e-7), step_length);
    transmitted *= 1.0 - a;
    alpha_sum += a;
    for (int j = 0; j < 3; ++j) colour[j] += a * c[k][j];
  }
  const double alpha = 1.0 - transmitted;
  if (alpha > 0.0) {
    const double weight = (1.0 - out[3]) * alpha;
    for (int j = 0; j < 3; ++j) out[j] += weight * colour[j] / alpha_sum;
    out[3] += weight;
    if (settings_.early_ray_termination && out[3] >= settings_.ert_threshold) return false;
  }
  return true;
}


void Oracle::trace(uint32_t px, uint32_t py, Vec3 origin, Vec3 dir, Vec3 spacing, double out[4], uint64_t& samples,
           const ReferenceOccupancy* occupancy, uint64_t* in_occupied) const {
  out[0] = out[1] = out[2] = out[3] = 0.0;
  Segment seg;
  if (!segment(origin, dir, seg)) return;
  if (settings_.clip.any() && !clip(origin, dir, seg)) return;
  const Effects& e = settings_.effects;
  if (e.jitter && seg.count >= 2) {  // jitterSegment()
    seg.front = seg.front + jitter_offset(px, py, e.jitter_seed) * seg.step;
    seg.count -= 1;
  }
  const Vec3 towards_eye = normalize(mul(dir, spacing)) * -1.0;
  if (channels_.size() > 1) {
    std::vector<std::array<double, 4>> maxima(channels_.size(), std::array<double, 4>{0, 0, 0, 0});
    if (settings_.blend == BlendMode::MinIp)
      for (size_t k = 0; k < channels_.size(); ++k) maxima[k] = minip_start(k);
    for (uint64_t i = seg.first; i < seg.count; ++i) {
      const Vec3 u = seg.front + double(i) * seg.step;
      if (occupancy && (*occupancy->occupancy)[block_index(u, occupancy->block, occupancy->map)] == 0)
        *in_occupied += channels_.size();
      if (!blend_channels(u, seg.step_length, out, maxima, samples)) break;
    }
    if (settings_.blend == BlendMode::Mip)
      for (const auto& m : maxima)
        for (int c = 0; c < 4; ++c) out[c] += m[c];
    if (settings_.blend == BlendMode::MinIp)
      for (const auto& m : maxima) {
        const double a = 1.0 - m[3];
        for (int c = 0; c < 3; ++c) out[c] += m[c] * a;
        out[3] += a;
      }
    if (settings_.blend == BlendMode::Average && seg.count > seg.first)
      for (int c = 0; c < 4; ++c) out[c] /= double(seg.count - seg.first);
    if (settings_.blend != BlendMode::Composite)
      for (int c = 0; c < 4; ++c) out[c] = std::min(out[c], 1.0);
    return;
  }
  if (settings_.blend == BlendMode::Iso) return trace_iso(seg, spacing, towards_eye, out, samples, occupancy, in_occupied);
  std::array<double, 4> minip = minip_start(0);  // MinIp: (rgb, t) of the most transparent sample
  for (uint64_t i = seg.first; i < seg.count; ++i) {
    const Vec3 u = seg.front + double(i) * seg.step;
    double rgba[4];
    const bool coarse = coarse_at(u);
    const double value = sample(u, coarse);
    lookup(value, rgba);
    ++samples;
    if (occupancy && (*occupancy->occupancy)[block_index(u, occupancy->block, occupancy->map)] == 0) ++*in_occupied;
    if (e.needs_gradient() && rgba[3] > 0.0) {
      const Vec3 g = gradient(u, spacing, coarse);
      if (e.transfer_2d) lookup_2d(value, length(g) * data_per_texel_, rgba);
      if (e.gradient_opacity) rgba[3] *= gradient_factor(length(g));
      if (e.shading) shade(rgba, g, towards_eye);
    }
    // The blend modes (BlendMode, shaders/raycast.comp): a sample of opacity 0 changes none.
    const BlendMode blend = settings_.blend;
    if (blend == BlendMode::MinIp) {
      double t[4];
      lookup_transparency(value, t, 0);
      if (t[3] > minip[3]) {
        for (int c = 0; c < 4; ++c) minip[c] = t[c];
        if (settings_.early_ray_termination && t[3] >= 1.0) break;
      }
    } else if (blend == BlendMode::Mip) {
      if (rgba[3] > out[3]) {
        for (int c = 0; c < 3; ++c) out[c] = rgba[c] * rgba[3];
        out[3] = rgba[3];
        if (settings_.early_ray_termination && rgba[3] >= 1.0) break;
      }
    } else if (blend == BlendMode::Average || blend == BlendMode::Additive) {
      if (rgba[3] > 0.0) {
        const double w = blend == BlendMode::Additive ? seg.step_length : 1.0;
        for (int c = 0; c < 3; ++c) out[c] += rgba[c] * rgba[3] * w;
        out[3] += rgba[3] * w;
        if (blend == BlendMode::Additive && settings_.early_ray_termination && out[0] >= 1.0 && out[1] >= 1.0 &&
            out[2] >= 1.0 && out[3] >= 1.0)
          break;
      }
    } else if (rgba[3] > 0.0) {
      const double alpha = 1.0 - std::pow(std::max(1.0 - rgba[3], 1.0e-7), seg.step_length);
      const double weight = (1.0 - out[3]) * alpha;
      for (int c = 0; c < 3; ++c) out[c] += weight * rgba[c];
      out[3] += weight;
      if (settings_.early_ray_termination && out[3] >= settings_.ert_threshold) break;
    }
  }
  if (settings_.blend == BlendMode::MinIp) {
    const double a = 1.0 - minip[3];
    for (int c = 0; c < 3; ++c) out[c] = minip[c] * a;
    out[3] = a;
  }
  if (settings_.blend == BlendMode::Average && seg.count > seg.first)
    for (int c = 0; c < 4; ++c) out[c] /= double(seg.count - seg.first);
  if (settings_.blend == BlendMode::Additive)
    for (int c = 0; c < 4; ++c) out[c] = std::min(out[c], 1.0);
}


void Oracle::trace_iso(const Segment& seg, Vec3 spacing, Vec3 towards_eye, double out[4], uint64_t& samples,
               const ReferenceOccupancy* occupancy, uint64_t* in_occupied) const {
  auto reached = [&](Vec3 u, bool coarse) { return sample(u, coarse) * mapping_.scale + mapping_.offset >= iso_position_; };
  for (uint64_t i = seg.first; i < seg.count; ++i) {
    Vec3 above = seg.front + double(i) * seg.step;
    bool coarse = coarse_at(above);
    ++samples;
    if (occupancy && (*occupancy->occupancy)[block_index(above, occupancy->block, occupancy->map)] == 0) ++*in_occupied;
    if (!reached(above, coarse)) continue;
    if (i > seg.first) {
      Vec3 below = seg.front + double(i - 1) * seg.step;
      for (uint32_t k = 0; k < shader::kIsoBisections; ++k) {
        const Vec3 middle = (below + above) * 0.5;
        const bool middle_coarse = coarse_at(middle);
        if (reached(middle, middle_coarse)) above = middle, coarse = middle_coarse;
        else below = middle;
      }
    }
    const double x = std::clamp(iso_position_, 0.0, double(shader::kLutSize - 1));
    const unsigned k = std::min(unsigned(x), shader::kLutSize - 2);
    double rgba[4] = {0, 0, 0, 1};
    for (int c = 0; c < 3; ++c) rgba[c] = lut_[4 * k + c] * (1.0 - (x - k)) + lut_[4 * (k + 1) + c] * (x - k);
    shade(rgba, gradient(above, spacing, coarse), towards_eye);
    for (int c = 0; c < 4; ++c) out[c] = rgba[c];
    return;
  }
}


}  // namespace sparsecast::reference_detail
