#include "view/histogram.hpp"

#include <algorithm>
#include <cmath>

namespace sparsecast::view {

std::vector<double> value_histogram(const Scene& scene, unsigned bins) {
  std::vector<double> counts(bins, 0.0);
  DenseVolume level;
  const DenseVolume* v = &scene.volume;
  if (scene.volume.data.empty() && scene.reader) {
    const auto& levels = scene.reader->levels();
    size_t pick = levels.size() - 1;
    for (size_t l = 0; l < levels.size(); ++l)
      if (uint64_t(levels[l].dims[0]) * levels[l].dims[1] * levels[l].dims[2] <= (16u << 20)) {
        pick = l;
        break;
      }
    level = scene.reader->read_level(uint32_t(pick));
    v = &level;
  }
  const size_t n = v->info.voxel_count();
  if (n == 0 || v->data.empty() || !(scene.hi > scene.lo)) return counts;
  const size_t stride = std::max<size_t>(1, n / (4u << 20));
  const size_t w = v->info.dims[0], h = v->info.dims[1];
  for (size_t i = 0; i < n; i += stride) {
    const double value = v->raw(i % w, (i / w) % h, i / (w * h));
    if (!std::isfinite(value)) continue;
    const double t = (value - scene.lo) / (scene.hi - scene.lo);
    if (t < 0 || t > 1) continue;
    counts[std::min<size_t>(bins - 1, size_t(t * bins))] += 1;
  }
  double top = 0;
  for (double& c : counts) top = std::max(top, c = std::log1p(c));
  if (top > 0)
    for (double& c : counts) c /= top;
  return counts;
}

}  // namespace sparsecast::view
