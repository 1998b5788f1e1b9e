#include "view/histogram.hpp"

#include <algorithm>
#include <cmath>

namespace sparsecast::view {

std::vector<double> value_histogram(const Scene& scene, unsigned bins) {
  if (bins == 0 || !(scene.hi > scene.lo)) return std::vector<double>(bins, 0.0);
  return panel_histogram(scene.histogram ? *scene.histogram : scene_histogram(scene), bins);
}

std::vector<double> panel_histogram(const ValueHistogram& h, unsigned bins) {
  std::vector<double> counts(bins, 0.0);
  if (bins == 0) return counts;
  // Bin b of h falls in panel bin b * bins / n (whole when bins divides n, as the panel's 128 does).
  const size_t n = h.counts.size();
  for (size_t b = 0; b < n; ++b) counts[std::min<size_t>(bins - 1, b * bins / n)] += double(h.counts[b]);
  double top = 0;
  for (double& c : counts) top = std::max(top, c = std::log1p(c));
  if (top > 0)
    for (double& c : counts) c /= top;
  return counts;
}

}  // namespace sparsecast::view
