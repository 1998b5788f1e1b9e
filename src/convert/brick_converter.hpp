#pragma once
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "io/scv_format.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {

struct ConvertOptions {
  int zstd_level = 3;
  std::optional<Vec3> spacing;  // overrides the source's spacing
  bool replace_output = false;  // --force: replace `output` even if it appeared during the run
  // Level l + 1 voxel from level l's 2x2x2: the mean (a faithful preview), or the maximum (each
  // coarse voxel at least every voxel it covers, so thin bright features stay visible in a
  // stand-in; per voxel, not per sample: trilinear sampling blends a maximum with its neighbours).
  scv::PyramidReduction pyramid = scv::PyramidReduction::Mean;
  // Called after each level-0 slice with (slices done, total slices).
  std::function<void(uint32_t, uint32_t)> progress;
};

struct ConvertStats {
  uint64_t input_bytes = 0, output_bytes = 0;
  uint64_t bricks = 0, empty_bricks = 0;
  uint32_t levels = 0;
  double value_min = 0, value_max = 0;
};

// Streams `source` slab by slab (one brick depth of slices) into a .scv brick file
// (formats/scv.md): level 0 and its 2x pyramid are built in one pass. Memory: two level-0 slabs
// (one is read while the other is processed), their compressed bricks, a few slices of apron
// and a half-size slab per coarser level. Bricks, block summaries and downsampling of a slab run
// in parallel (TBB). Written to a temporary file and renamed.
ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options);

}  // namespace sparsecast
