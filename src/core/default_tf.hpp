#pragma once
// The transfer function drawn when none is given (no --tf, no scene table): a grey opacity ramp
// chosen from the volume's value histogram, so that `render VOLUME -o out.png` shows the data
// instead of an opaque silhouette. One rule for every command and the viewer (load_scene calls
// it); docs/usage.md "The default transfer function" states it with its numbers.
#include <cstdint>
#include <vector>

#include "core/transfer_function.hpp"
#include "core/volume.hpp"

namespace sparsecast {

// Counts of values over [lo, hi] in equal bins (bin b holds lo + b * w <= v < lo + (b + 1) * w,
// w = (hi - lo) / bins, v == hi in the last bin); values outside [lo, hi] and non-finite ones are
// not counted.
struct ValueHistogram {
  double lo = 0, hi = 1;
  std::vector<uint64_t> counts;
  uint64_t total() const;
};

inline constexpr unsigned kDefaultTfBins = 1024;
// Samples of a volume in memory beyond which only every k-th voxel is counted (k fixed by the
// voxel count: the same volume always gives the same histogram).
inline constexpr uint64_t kDefaultTfSamples = uint64_t(16) << 20;
// The ramp's top opacity (per voxel step): low enough that a ray crosses ~20 voxels of the
// brightest material before it is 90 % opaque, so interiors show.
inline constexpr double kDefaultTfAlpha = 0.1;
// Grey at the ramp's foot (white at its top).
inline constexpr double kDefaultTfGreyLow = 0.25;
// The ramp's top: this fraction of the voxels above the threshold lies below it.
inline constexpr double kDefaultTfTopQuantile = 0.995;

// Histogram of a volume's voxels (every voxel up to kDefaultTfSamples, else every k-th in index
// order, k = ceil(count / kDefaultTfSamples)).
ValueHistogram value_histogram(const DenseVolume& volume, double lo, double hi, unsigned bins = kDefaultTfBins);
// Adds the voxels of `volume` (all of them) to `h`.
void add_to_histogram(ValueHistogram& h, const DenseVolume& volume, size_t stride = 1);

// The rule: t0 = Otsu's threshold of the histogram (the bin edge that maximises the between-class
// variance: background against the rest), t1 = the kDefaultTfTopQuantile quantile of the counts
// above t0 (linear within its bin); points (t0: grey kDefaultTfGreyLow, opacity 0) and (t1: white,
// opacity kDefaultTfAlpha), clamped outside. Falls back to the plain ramp over the upper three
// quarters of [lo, hi] (the rule before) where the histogram cannot separate anything: an empty
// or single-bin histogram, lo == hi.
TransferFunction default_transfer_function(const ValueHistogram& h);
// That plain ramp: white, opacity 0 at lo + (hi - lo) / 4 rising to 1 at hi (lo + 1 when hi <= lo).
TransferFunction plain_ramp(double lo, double hi);

}  // namespace sparsecast
