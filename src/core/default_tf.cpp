#include "core/default_tf.hpp"

#include <algorithm>
#include <cmath>

namespace sparsecast {

uint64_t ValueHistogram::total() const {
  uint64_t n = 0;
  for (uint64_t c : counts) n += c;
  return n;
}

void add_to_histogram(ValueHistogram& h, const DenseVolume& v, size_t stride) {
  const size_t n = v.info.voxel_count(), bins = h.counts.size();
  if (n == 0 || v.data.empty() || bins == 0 || !(h.hi > h.lo)) return;
  const double scale = double(bins) / (h.hi - h.lo);
  const size_t w = v.info.dims[0], hh = v.info.dims[1];
  for (size_t i = 0; i < n; i += stride) {
    const double value = v.raw(i % w, (i / w) % hh, i / (w * hh));
    if (!(value >= h.lo && value <= h.hi)) continue;  // NaN fails both
    // (value - lo) * scale is in [0, bins]; the cast truncates, hi itself goes to the last bin.
    h.counts[std::min(bins - 1, size_t((value - h.lo) * scale))] += 1;
  }
}

ValueHistogram value_histogram(const DenseVolume& volume, double lo, double hi, unsigned bins) {
  ValueHistogram h;
  h.lo = lo, h.hi = hi;
  h.counts.assign(bins, 0);
  const uint64_t n = volume.info.voxel_count();
  const size_t stride = size_t(std::max<uint64_t>(1, (n + kDefaultTfSamples - 1) / kDefaultTfSamples));
  add_to_histogram(h, volume, stride);
  return h;
}

TransferFunction plain_ramp(double lo, double hi) {
  return TransferFunction::ramp(lo + 0.25 * (hi - lo), hi > lo ? hi : lo + 1.0);
}

TransferFunction default_transfer_function(const ValueHistogram& h) {
  const double lo = h.lo, hi = h.hi;
  const size_t bins = h.counts.size();
  const uint64_t total = h.total();
  const auto fallback = [&] { return plain_ramp(lo, hi); };
  if (!(hi > lo) || bins < 2 || total == 0) return fallback();
  // Otsu: the split after bin k that maximises w0 w1 (mu0 - mu1)^2, over bin indexes (the bins are
  // equal, so indexes stand for values). Sums of counts are exact in uint64; the products in
  // double lose only rounding, and ties keep the first k, so the choice is deterministic.
  double sum_all = 0;
  for (size_t b = 0; b < bins; ++b) sum_all += double(b) * double(h.counts[b]);
  uint64_t below = 0;
  double sum_below = 0, best = -1;
  size_t k = bins;  // none yet
  for (size_t b = 0; b + 1 < bins; ++b) {
    below += h.counts[b];
    sum_below += double(b) * double(h.counts[b]);
    const uint64_t above = total - below;
    if (below == 0 || above == 0) continue;
    const double m0 = sum_below / double(below), m1 = (sum_all - sum_below) / double(above);
    const double between = double(below) * double(above) * (m0 - m1) * (m0 - m1);
    if (between > best) best = between, k = b;
  }
  if (k == bins) return fallback();  // every count in one bin
  const double width = (hi - lo) / double(bins);
  const double t0 = lo + double(k + 1) * width;
  // The quantile of the counts above the threshold: the bin where the running count reaches it,
  // and the fraction of that bin's count still needed (uniform within the bin).
  uint64_t above = 0;
  for (size_t b = k + 1; b < bins; ++b) above += h.counts[b];
  const double target = kDefaultTfTopQuantile * double(above);
  double run = 0, t1 = hi;
  for (size_t b = k + 1; b < bins; ++b) {
    const double c = double(h.counts[b]);
    if (c > 0 && run + c >= target) {
      t1 = lo + (double(b) + (target - run) / c) * width;
      break;
    }
    run += c;
  }
  // t1 > t0 unless the quantile lands at the threshold's edge (all counts above in its next bin at
  // its very start): then the ramp ends at that bin's top.
  if (!(t1 > t0)) t1 = std::min(hi, t0 + width);
  if (!(t1 > t0)) return fallback();
  TransferFunction tf;
  const double g = kDefaultTfGreyLow;
  tf.points = {{t0, {g, g, g, 0.0}}, {t1, {1.0, 1.0, 1.0, kDefaultTfAlpha}}};
  return tf;
}

}  // namespace sparsecast
