#include "core/effects.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "util/error.hpp"
#include "shared_types.h"

namespace sparsecast {

void validate(const Effects& e) {
  auto finite_in = [](double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; };
  if (!finite_in(e.ambient, 0, 10) || !finite_in(e.diffuse, 0, 10) || !finite_in(e.specular, 0, 10))
    throw Error("shading: ambient, diffuse and specular must be numbers in [0, 10]");
  // pow(0, s) is undefined in GLSL for s <= 0; below 1 the highlight has no peak anyway.
  if (!finite_in(e.shininess, 1, 1e4)) throw Error("shading: shininess must be in [1, 10000]");
  if (e.lights.size() > shader::kMaxLights)
    throw Error("shading: at most " + std::to_string(shader::kMaxLights) + " lights");
  for (const Light& l : e.lights) {
    for (double c : l.colour)
      if (!finite_in(c, 0, 100)) throw Error("shading: light colours must be numbers in [0, 100]");
    if (!l.headlight && !(std::isfinite(length(l.direction)) && length(l.direction) > 1e-12))
      throw Error("shading: a light direction must be a finite non-zero vector");
  }
  if (e.transfer_2d) {
    const size_t rows = e.transfer_2d_rows.size();
    if (rows == 0 || rows > shader::kMaxTransfer2DRows || e.transfer_2d_gradients.size() != rows)
      throw Error("transfer_2d: needs 1 to " + std::to_string(shader::kMaxTransfer2DRows) +
                  " rows, each with a gradient magnitude and points");
    for (size_t i = 0; i < rows; ++i) {
      const double g = e.transfer_2d_gradients[i];
      if (!finite_in(g, 0, 1e30)) throw Error("transfer_2d: gradient magnitudes must be finite, >= 0 and <= 1e30");
      if (i && !(g > e.transfer_2d_gradients[i - 1]))
        throw Error("transfer_2d: gradient magnitudes must increase from row to row");
      if (e.transfer_2d_rows[i].points.empty()) throw Error("transfer_2d: a row has no points");
    }
  }
  if (e.gradient_opacity) {
    if (e.gradient_points.empty()) throw Error("gradient_opacity: needs at least one point [magnitude, factor]");
    for (size_t i = 0; i < e.gradient_points.size(); ++i) {
      const auto& p = e.gradient_points[i];
      if (!finite_in(p[0], 0, 1e300)) throw Error("gradient_opacity: magnitudes must be finite and >= 0");
      if (!finite_in(p[1], 0, 1)) throw Error("gradient_opacity: factors must be in [0, 1]");
      if (i && p[0] < e.gradient_points[i - 1][0]) throw Error("gradient_opacity: points must be sorted by magnitude");
    }
  }
}

std::vector<float> build_transfer_2d_lut(const Effects& e, const ValueMapping& mapping, unsigned lut_size) {
  std::vector<float> out;
  for (const TransferFunction& row : e.transfer_2d_rows) {
    const std::vector<float> lut = build_lut(row, mapping, lut_size);
    out.insert(out.end(), lut.begin(), lut.end());
  }
  return out;
}

std::vector<float> transfer_2d_envelope(const std::vector<float>& lut_2d, size_t rows, unsigned lut_size) {
  std::vector<float> out(4 * size_t(lut_size), 0.0f);
  for (size_t r = 0; r < rows; ++r)
    for (size_t i = 0; i < out.size(); ++i) out[i] = std::max(out[i], lut_2d[r * out.size() + i]);
  return out;
}

std::vector<Light> effective_lights(const Effects& e) {
  return e.lights.empty() ? std::vector<Light>{Light{}} : e.lights;
}

std::vector<float> build_gradient_table(const Effects& e, unsigned n, double& table_max) {
  std::vector<float> table(n, 1.0f);
  table_max = 1.0;
  if (!e.gradient_opacity || e.gradient_points.empty()) return table;
  const auto& pts = e.gradient_points;
  table_max = pts.back()[0] > 0 ? pts.back()[0] : 1.0;
  for (unsigned k = 0; k < n; ++k) {
    const double m = table_max * double(k) / double(n - 1);
    // Linear between points, clamped outside; equal magnitudes make a step (right-continuous).
    auto upper = std::upper_bound(pts.begin(), pts.end(), m, [](double v, const auto& p) { return v < p[0]; });
    double f;
    if (upper == pts.begin()) f = pts.front()[1];
    else if (upper == pts.end()) f = pts.back()[1];
    else {
      const auto& a = *(upper - 1);
      const auto& b = *upper;
      f = a[1] + (m - a[0]) / (b[0] - a[0]) * (b[1] - a[1]);
    }
    table[k] = float(f);
  }
  return table;
}

uint32_t hash_u32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}

double jitter_offset(uint32_t px, uint32_t py, uint32_t seed) {
  return double(hash_u32(px ^ hash_u32(py ^ hash_u32(seed))) >> 8) * (1.0 / 16777216.0);
}

}  // namespace sparsecast
