#pragma once
#include <optional>
#include <string>

#include "core/volume.hpp"

namespace sparsecast {

// Dims and type from a file name such as "name_256x256x178_uint8.raw" or
// "osv_kingsnake_256x256x199_uint8_from_zfp.raw": the first "_WxHxD_TYPE" in the name.
struct RawNameInfo {
  Dims dims;
  VoxelType type;
};
std::optional<RawNameInfo> parse_raw_name(const std::string& path);

struct RawReadOptions {
  std::optional<Dims> dims;       // overrides the name
  std::optional<VoxelType> type;  // overrides the name
  Vec3 spacing{1, 1, 1};
  std::optional<uint32_t> channel;    // the channel of a multi-channel OME-TIFF or OME-Zarr
  std::optional<uint32_t> timepoint;  // the timepoint of an OME-TIFF or OME-Zarr (else 0)
  std::optional<uint32_t> level;      // the dataset of an OME-Zarr multiscale (OME-Zarr groups only; else 0)
  bool allow_truncated = false;       // a multi-page TIFF cut short: its whole pages, with a warning
};

// Reads a whole raw volume (input.cpp: the raw SlabSource, read_whole). Checks that the file size equals dims * voxel size and says what it
// expected otherwise. Float voxels that are NaN or +-Inf are replaced by a documented rule (see
// docs/usage.md): NaN and -Inf become the smallest finite value, +Inf the largest; the count of
// replaced voxels is returned in `replaced_non_finite`.
DenseVolume read_raw_volume(const std::string& path, const RawReadOptions& options,
                            size_t* replaced_non_finite = nullptr);

// Throws Error unless `path` is a regular file: a directory, /dev/zero or a FIFO has no size to
// check dimensions against (and a FIFO would block the open).
void require_regular_file(const std::string& path);

}  // namespace sparsecast
