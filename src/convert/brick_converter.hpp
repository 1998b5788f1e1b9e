#pragma once
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "io/slab_source.hpp"

namespace sparsecast {

struct ConvertOptions {
  int zstd_level = 3;
  std::optional<Vec3> spacing;  // overrides the source's spacing
  // Called after each level-0 slice with (slices done, total slices).
  std::function<void(uint32_t, uint32_t)> progress;
};

struct ConvertStats {
  uint64_t input_bytes = 0, output_bytes = 0;
  uint64_t bricks = 0, empty_bricks = 0;
  uint32_t levels = 0;
  double value_min = 0, value_max = 0;
};

// Streams `source` slice by slice into a .scv brick file (formats/scv.md): level 0 and its 2x
// pyramid are built in one pass, each level holding one slab of brick depth plus a few slices;
// bricks of a slab are compressed in parallel (TBB). Written to a temporary file and renamed.
ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options);

}  // namespace sparsecast
