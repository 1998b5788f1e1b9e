#include "view/tf_model.hpp"

#include <algorithm>
#include <cmath>

#include "util/error.hpp"

namespace sparsecast::view {
namespace {

using RGB = std::array<double, 3>;
struct Stop {
  double t;
  RGB rgb;
};

// Stops sampled from matplotlib's viridis, inferno and bone and from Moreland's cool to warm
// (ParaView's default map); colours are linear between stops.
const std::vector<Stop>& stops(const std::string& name) {
  static const std::vector<Stop> grayscale = {{0, {0, 0, 0}}, {1, {1, 1, 1}}};
  static const std::vector<Stop> viridis = {
      {0.000, {0.267004, 0.004874, 0.329415}}, {0.125, {0.275191, 0.194905, 0.496005}},
      {0.250, {0.229739, 0.322361, 0.545706}}, {0.375, {0.172719, 0.448791, 0.557885}},
      {0.500, {0.127568, 0.566949, 0.550556}}, {0.625, {0.157851, 0.683765, 0.501686}},
      {0.750, {0.369214, 0.788888, 0.382914}}, {0.875, {0.678489, 0.863742, 0.189503}},
      {1.000, {0.993248, 0.906157, 0.143936}}};
  static const std::vector<Stop> inferno = {
      {0.000, {0.001462, 0.000466, 0.013866}}, {0.125, {0.087411, 0.044556, 0.224813}},
      {0.250, {0.258234, 0.038571, 0.406485}}, {0.375, {0.416331, 0.090203, 0.432943}},
      {0.500, {0.578304, 0.148039, 0.404411}}, {0.625, {0.735683, 0.215906, 0.330245}},
      {0.750, {0.865006, 0.316822, 0.226055}}, {0.875, {0.954506, 0.468744, 0.099874}},
      {1.000, {0.988362, 0.998364, 0.644924}}};
  static const std::vector<Stop> cool_warm = {
      {0.00, {0.231373, 0.298039, 0.752941}}, {0.25, {0.552, 0.690, 0.996}}, {0.50, {0.865003, 0.865003, 0.865003}},
      {0.75, {0.958, 0.604, 0.482}},          {1.00, {0.705882, 0.015686, 0.149020}}};
  static const std::vector<Stop> bone = {
      {0, {0, 0, 0}}, {0.375, {0.319, 0.319, 0.444}}, {0.75, {0.652, 0.777, 0.777}}, {1, {1, 1, 1}}};
  if (name == "grayscale") return grayscale;
  if (name == "viridis") return viridis;
  if (name == "inferno") return inferno;
  if (name == "cool to warm") return cool_warm;
  if (name == "bone") return bone;
  throw Error("unknown colour map '" + name + "' (known: grayscale, viridis, inferno, cool to warm, bone, scene)");
}

}  // namespace

const std::vector<std::string>& colormap_names() {
  static const std::vector<std::string> names = {"scene", "grayscale", "viridis", "inferno", "cool to warm", "bone"};
  return names;
}

std::array<double, 3> colormap(const std::string& name, double t) {
  const std::vector<Stop>& s = stops(name);
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0);
  size_t i = 1;
  while (i + 1 < s.size() && s[i].t < t) ++i;
  const double u = (t - s[i - 1].t) / (s[i].t - s[i - 1].t);  // stops strictly increase: > 0
  RGB out;
  for (int c = 0; c < 3; ++c) out[c] = s[i - 1].rgb[c] + u * (s[i].rgb[c] - s[i - 1].rgb[c]);
  return out;
}

TfModel::TfModel(const TransferFunction& start, double lo, double hi)
    : scene_colours_(start), lo_(lo), hi_(hi > lo ? hi : lo + 1), range_lo_(lo_), range_hi_(hi_) {
  for (const auto& p : start.points) points_.push_back({p.value, std::clamp(p.rgba[3], 0.0, 1.0)});
  if (points_.empty()) points_ = {{lo_, 0.0}, {hi_, 1.0}};
  if (points_.size() == 1) points_.push_back({points_[0].value + (hi_ - lo_) * 1e-3, points_[0].alpha});
}

size_t TfModel::add(double value, double alpha) {
  alpha = std::clamp(alpha, 0.0, 1.0);
  auto at = std::upper_bound(points_.begin(), points_.end(), value,
                             [](double v, const OpacityPoint& p) { return v < p.value; });
  // The insert may reallocate: the index is taken from the iterator it returns, after it.
  const auto inserted = points_.insert(at, OpacityPoint{value, alpha});
  return size_t(inserted - points_.begin());
}

void TfModel::move(size_t i, double value, double alpha) {
  if (i >= points_.size()) return;
  const double lo = i > 0 ? points_[i - 1].value : -INFINITY;
  const double hi = i + 1 < points_.size() ? points_[i + 1].value : INFINITY;
  points_[i].value = std::clamp(value, lo, hi);
  points_[i].alpha = std::clamp(alpha, 0.0, 1.0);
}

bool TfModel::remove(size_t i) {
  if (i >= points_.size() || points_.size() <= 2) return false;
  points_.erase(points_.begin() + long(i));
  return true;
}

void TfModel::set_points(std::vector<OpacityPoint> points) {
  if (points.size() < 2) throw Error("a transfer function needs at least two opacity points");
  for (auto& p : points) {
    if (!std::isfinite(p.value) || !std::isfinite(p.alpha)) throw Error("transfer function points must be finite");
    p.alpha = std::clamp(p.alpha, 0.0, 1.0);
  }
  std::stable_sort(points.begin(), points.end(), [](const auto& a, const auto& b) { return a.value < b.value; });
  points_ = std::move(points);
}

void TfModel::set_colormap(const std::string& name) {
  if (name != "scene") stops(name);  // throws for an unknown name
  colormap_ = name;
}

void TfModel::set_window(double lo, double hi) {
  if (!(std::isfinite(lo) && std::isfinite(hi) && lo < hi)) throw Error("the colour window needs lo < hi");
  lo_ = lo, hi_ = hi;
}

double TfModel::alpha_at(double value) const {
  TransferFunction curve;
  for (const auto& p : points_) curve.points.push_back({p.value, {0, 0, 0, p.alpha}});
  return curve.evaluate(value)[3];
}

std::array<double, 3> TfModel::colour_at(double value) const {
  if (colormap_ == "scene") {
    const auto c = scene_colours_.evaluate(value);
    return {c[0], c[1], c[2]};
  }
  return colormap(colormap_, (value - lo_) / (hi_ - lo_));
}

TransferFunction TfModel::build() const {
  std::vector<double> values;
  for (const auto& p : points_) values.push_back(p.value);
  if (colormap_ == "scene") {
    for (const auto& p : scene_colours_.points) values.push_back(p.value);
  } else {
    constexpr int kStops = 33;
    for (int k = 0; k < kStops; ++k) values.push_back(lo_ + (hi_ - lo_) * k / (kStops - 1));
  }
  std::sort(values.begin(), values.end());
  values.erase(std::unique(values.begin(), values.end()), values.end());
  TransferFunction tf;
  // A step in the opacity curve (two points at one value) stays a step: both points are kept,
  // the left one with the alpha before the step.
  for (double v : values) {
    const RGB c = colour_at(v);
    auto first = std::lower_bound(points_.begin(), points_.end(), v,
                                  [](const OpacityPoint& p, double x) { return p.value < x; });
    auto last = std::upper_bound(points_.begin(), points_.end(), v,
                                 [](double x, const OpacityPoint& p) { return x < p.value; });
    if (last - first >= 2) {
      tf.points.push_back({v, {c[0], c[1], c[2], first->alpha}});
      tf.points.push_back({v, {c[0], c[1], c[2], (last - 1)->alpha}});
    } else {
      tf.points.push_back({v, {c[0], c[1], c[2], alpha_at(v)}});
    }
  }
  return tf;
}

}  // namespace sparsecast::view
