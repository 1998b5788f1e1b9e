#include "core/transfer_function.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "util/error.hpp"
#include "util/json_input.hpp"

namespace sparsecast {

std::array<double, 4> TransferFunction::evaluate(double value) const {
  if (points.empty()) return {0, 0, 0, 0};
  auto upper = std::upper_bound(points.begin(), points.end(), value,
                                [](double v, const Point& p) { return v < p.value; });
  if (upper == points.begin()) return points.front().rgba;
  if (upper == points.end()) return points.back().rgba;
  const Point& a = *(upper - 1);
  const Point& b = *upper;
  // a.value <= value < b.value, so the denominator is > 0 even with duplicate positions. Points
  // near +-DBL_MAX (ramp:-1e308:1e308) overflow the differences to inf (t = 0: black); halving
  // every term first cannot overflow and changes t by at most a rounding.
  const double span = b.value - a.value;
  const double t = std::isfinite(span) ? (value - a.value) / span
                                       : (value / 2 - a.value / 2) / (b.value / 2 - a.value / 2);
  std::array<double, 4> out;
  for (int c = 0; c < 4; ++c) out[c] = a.rgba[c] + t * (b.rgba[c] - a.rgba[c]);
  return out;
}

TransferFunction TransferFunction::from_json_text(const std::string& text,
                                                  const std::string& origin) {
  const nlohmann::json doc = parse_json(text, "transfer function " + origin);
  if (!doc.is_object() || !doc.contains("points") || !doc["points"].is_array())
    throw Error("transfer function " + origin + ": expected {\"points\": [[value, r, g, b, a], ...]}");
  TransferFunction tf;
  size_t index = 0;
  for (const auto& p : doc["points"]) {
    if (!p.is_array() || p.size() != 5)
      throw Error("transfer function " + origin + ": point " + std::to_string(index) +
                  " is not [value, r, g, b, a]");
    Point point{};
    for (int c = 0; c < 5; ++c) {
      if (!p[c].is_number())
        throw Error("transfer function " + origin + ": point " + std::to_string(index) +
                    " has a non-numeric entry");
      const double v = p[c].get<double>();
      if (!std::isfinite(v))
        throw Error("transfer function " + origin + ": point " + std::to_string(index) +
                    " is not finite");
      if (c == 0) {
        point.value = v;
      } else {
        if (v < 0.0 || v > 1.0)
          throw Error("transfer function " + origin + ": point " + std::to_string(index) +
                      " has r, g, b or a outside [0, 1]");
        point.rgba[c - 1] = v;
      }
    }
    tf.points.push_back(point);
    ++index;
  }
  if (tf.points.empty()) throw Error("transfer function " + origin + ": no points");
  std::stable_sort(tf.points.begin(), tf.points.end(),
                   [](const Point& a, const Point& b) { return a.value < b.value; });
  return tf;
}

TransferFunction TransferFunction::from_file(const std::string& path) {
  return from_json_text(read_json_file(path, "transfer function file"), "'" + path + "'");
}

TransferFunction TransferFunction::ramp(double lo, double hi) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi))
    throw Error("ramp transfer function needs finite LO < HI");
  TransferFunction tf;
  tf.points = {{lo, {1, 1, 1, 0}}, {hi, {1, 1, 1, 1}}};
  return tf;
}

TransferFunction TransferFunction::parse_option(const std::string& option) {
  if (option.rfind("ramp:", 0) == 0) {
    const std::string rest = option.substr(5);
    const auto colon = rest.find(':');
    if (colon == std::string::npos) throw Error("--tf ramp needs the form ramp:LO:HI");
    try {
      size_t used_lo = 0, used_hi = 0;
      const std::string lo_text = rest.substr(0, colon), hi_text = rest.substr(colon + 1);
      const double lo = std::stod(lo_text, &used_lo);
      const double hi = std::stod(hi_text, &used_hi);
      if (used_lo != lo_text.size() || used_hi != hi_text.size()) throw std::invalid_argument("");
      return ramp(lo, hi);
    } catch (const std::logic_error&) {
      throw Error("--tf ramp:LO:HI needs two numbers, got '" + option + "'");
    }
  }
  return from_file(option);
}

ValueMapping make_value_mapping(VoxelType type, double lo, double hi, unsigned lut_size) {
  if (!(hi > lo)) {  // constant volume: any non-empty range will do
    // lo + 1 == lo once |lo| >= 2^53 (a float volume of 1e20s): widen relative to lo instead, or
    // the table scale 1 / (hi - lo) is infinite.
    const double d = std::max(1.0, std::abs(lo) * 0x1p-40);
    hi = lo + d;
    if (!std::isfinite(hi)) hi = lo, lo -= d;
  }
  ValueMapping m;
  m.lo = lo;
  m.hi = hi;
  // raw = a * texel + b (affine, see raw_from_texel); index = (raw - lo) * k.
  const double b = raw_from_texel(type, 0.0);
  const double a = raw_from_texel(type, 1.0) - b;
  const double k = (lut_size - 1) / (hi - lo);
  m.scale = a * k;
  m.offset = (b - lo) * k;
  return m;
}

TransferFunction TransferFunction::window(std::array<double, 3> rgb, double lo, double hi, double gamma) {
  if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi))
    throw Error("channel window " + std::to_string(lo) + ":" + std::to_string(hi) + " must have LO < HI");
  if (!(std::isfinite(gamma) && gamma > 0)) throw Error("channel gamma must be a number > 0");
  TransferFunction tf;
  const int steps = gamma == 1.0 ? 1 : 256;
  for (int k = 0; k <= steps; ++k) {
    const double t = double(k) / steps;
    // The end points are exact: value lo (t = 0) has opacity 0, so a channel is transparent
    // below its window and skipping passes over it.
    const double value = k == steps ? hi : lo + (hi - lo) * t;
    tf.points.push_back({value, {rgb[0], rgb[1], rgb[2], k == 0 ? 0.0 : std::pow(t, gamma)}});
  }
  return tf;
}

std::vector<float> build_lut(const TransferFunction& tf, const ValueMapping& mapping,
                             unsigned lut_size) {
  std::vector<float> lut(4 * size_t(lut_size));
  for (unsigned k = 0; k < lut_size; ++k) {
    const double value = mapping.lo + (mapping.hi - mapping.lo) * k / (lut_size - 1);
    const auto rgba = tf.evaluate(value);
    for (int c = 0; c < 4; ++c) lut[4 * k + c] = float(rgba[c]);
  }
  return lut;
}

}  // namespace sparsecast
