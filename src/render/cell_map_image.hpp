#pragma once
// The cell map (core/cell_map.hpp) of a dense integer volume on the device: a host copy of the
// voxels to rebuild it from at each new table, the cell occupancy, the per-block cell masks (125
// bits per 4^3 block) as the RGBA32_UINT image the ray caster reads (kBindingCellMap), and its
// staging buffer. Built when a frame first asks for it after a table change (set_table only
// marks it stale), so that frames without cell skipping never pay for it.
#include <cstdint>
#include <memory>
#include <vector>

#include "maps/cell_map.hpp"
#include "gpu/buffer.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"

namespace sparsecast {

struct CellMapTimes {
  double cells_ms = 0, masks_ms = 0;  // host wall clock: cell_occupancy; block_cell_masks and the upload
};

class CellMapImage {
 public:
  // Volumes of more bytes keep no copy and get no cell map: the copy, the cells (1 byte per
  // voxel) and the masks (2 bits per voxel, on the host, in staging and on the device) would
  // more than double the memory the volume takes.
  static constexpr uint64_t kMaxVolumeBytes = uint64_t(256) << 20;

  explicit CellMapImage(gpu::Context& context);
  // A new dense volume: keeps a copy of its voxels where it can have a cell map
  // (cell_map_supported, at most kMaxVolumeBytes). The map follows at the first build.
  void reset(const DenseVolume& volume, const ValueMapping& mapping, const Dims& map);
  void clear();  // a sparse volume, or none: no cell map
  bool available() const { return volume_.info.voxel_count() > 0; }
  // The table's opacity prefix (opacity_prefix): the map is rebuilt before the next frame that reads it.
  void set_table(std::vector<uint32_t> prefix);
  bool ready() const { return image_ != nullptr && !stale_; }
  bool has_table() const { return !prefix_.empty(); }
  // Of the cells in the masks of blocks with any visible cell, the visible fraction (last build).
  // Cell skipping pays where it is at most 3/4: measured on lavapipe (docs/benchmarks.md) 1.05-1.14x
  // at 0.15-0.32 (marmoset, king snake, chest CT views), 1.05-1.07x at 0.63 (stag beetle),
  // 1.02x at 0.84 (MRI head), 0.91x at 0.88 (king snake at 43.9 % occupancy, Table 1).
  double visible_fraction() const { return visible_fraction_; }
  bool pays() const { return ready() && visible_fraction_ <= 0.75; }
  CellMapTimes build();  // waits
  const CellMapTimes& last_build() const { return last_; }  // the times of the last build
  const gpu::Image& image() const { return image_ ? *image_ : *stand_in_; }  // stand-in: 1x1x1, never read

 private:
  gpu::Context& context_;
  DenseVolume volume_;
  ValueMapping mapping_{};
  std::vector<uint32_t> prefix_;
  bool stale_ = true;
  double visible_fraction_ = 1.0;
  CellMapTimes last_{};
  Dims map_{};
  std::vector<uint8_t> occupancy_;
  std::vector<uint32_t> masks_;
  std::unique_ptr<gpu::Image> image_, stand_in_;
  std::unique_ptr<gpu::Buffer> staging_;
};

}  // namespace sparsecast
