#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/channel.hpp"

#include "io/scv_format.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {

// When a level is built in waves of bands (level_builder.hpp) rather than a slab at a time: the
// file is the same byte for byte either way, only memory differs. At 32 MiB the 1 GiB heart
// (1024^3) and the 4 GiB benchmark volume (2048^2 slices: a next level's slab of exactly 32 MiB)
// are built a slab at a time, as before; a 34640^2 page's levels 0 to 2 in waves. Tests lower the
// bounds to run the waves on small volumes.
struct ConvertBanding {
  // A next level's slab above this is written and read in waves, its rows released behind them.
  uint64_t window_bytes = uint64_t(32) << 20;
  // A level's summary chunks (all layers of a slab) above this are compressed as they are written.
  uint64_t stream_bytes = uint64_t(32) << 20;
  uint32_t wave_bands = 0;  // bands per wave; 0: four per thread, at least 8
};

struct ConvertOptions {
  int zstd_level = 3;
  std::optional<Vec3> spacing;  // overrides the source's spacing
  bool replace_output = false;  // --force: replace `output`; without it an output that exists (or appears) stays
  // Level l + 1 voxel from level l's 2x2x2: the mean (a faithful preview), or the maximum (each
  // coarse voxel at least every voxel it covers, so thin bright features stay visible in a
  // stand-in; per voxel, not per sample: trilinear sampling blends a maximum with its neighbours).
  scv::PyramidReduction pyramid = scv::PyramidReduction::Mean;
  // Called after each level-0 slab with (slices done, total slices), over all channels.
  std::function<void(uint32_t, uint32_t)> progress;
  ConvertBanding banding;
};

struct ConvertStats {
  uint64_t input_bytes = 0, output_bytes = 0;
  uint64_t bricks = 0, empty_bricks = 0;
  uint32_t levels = 0;
  double value_min = 0, value_max = 0;
};

// Streams `source` slab by slab (one brick depth of slices) into a .scv brick file
// (formats/scv.md): level 0 and its 2x pyramid are built in one pass. Memory: two level-0 slabs
// (one is read while the other is processed; none where the source reads rows), their
// compressed bricks, a few slices of apron and a half-size slab per coarser level, or, for large
// slices (ConvertBanding), waves of rows of them. Bricks, block summaries and downsampling of a
// slab run in parallel (TBB). Written to a temporary file and renamed.
ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options);

// The channels of a multi-channel volume (one file's channels, or one file per channel).
struct ChannelInputs {
  uint32_t count = 1;  // 1..kMaxChannels
  // Opens channel c (called once per channel, c = 0, 1, ..., each source dropped when its channel
  // is written); every channel must have channel 0's dimensions and voxel type.
  std::function<std::unique_ptr<SlabSource>(uint32_t c)> open;
  // Empty, or `count` entries for the metadata's "channels" (scv::encode_channels).
  std::vector<ChannelDisplay> display;
  std::string description;  // the metadata's "source"; empty: channel 0's description
};

// Opens channel c > 0 of `inputs` and checks it against channel 0's `first` (the same dimensions
// and voxel type, else one line naming both): the one check of the one-process and the
// distributed convert.
std::unique_ptr<SlabSource> open_channel(const ChannelInputs& inputs, uint32_t c, const VolumeInfo& first);

// The same for several channels on one brick grid and pyramid (formats/scv.md): the pipeline
// above runs once per channel into the same file, so memory is what one channel needs; a level's
// brick and summary indexes hold every channel's entries, channel after channel. Spacing, origin
// and "source_metadata" are channel 0's; the header's value range is over all channels. One
// channel with no display gives exactly what convert_to_scv writes.
ConvertStats convert_channels_to_scv(const ChannelInputs& inputs, const std::string& output,
                                     const ConvertOptions& options);

}  // namespace sparsecast
