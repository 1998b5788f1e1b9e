#pragma once
// One Zarr array opened (zarr_open.cpp): its store, metadata, axes and what the reader says of it.
// open_zarr_source makes a SlabSource of it; the in-place brick reader (zarr_bricks.hpp) and the
// in-place index (convert/zarr_index.hpp) use it directly.
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/channel.hpp"
#include "core/volume.hpp"
#include "io/chunk_store.hpp"
#include "io/raw_volume.hpp"
#include "io/zarr_metadata.hpp"

namespace sparsecast::zarr {

struct OpenedArray {
  std::shared_ptr<ChunkStore> store;
  ArrayMeta meta;
  VolumeInfo info;
  std::vector<uint64_t> position;  // per axis: the index of a leading axis (channel, time), else 0
  int ax_x = 0, ax_y = 0, ax_z = -1;
  nlohmann::json metadata;
  std::string description;
  std::vector<ChannelDisplay> channels;
  std::string group;  // the OME-Zarr group's key; "" for an array with none
  size_t levels = 1;  // datasets of the group's multiscale (1 without one)
  size_t level = 0;   // the one opened
};

// The array `input` names (a group: its options.level, default 0), as open_zarr_source reads it;
// throws Error as that does.
OpenedArray open_array(std::shared_ptr<ChunkStore> store, const std::string& input, const RawReadOptions& options);

}  // namespace sparsecast::zarr
