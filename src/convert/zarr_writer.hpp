#pragma once
#include <cstdint>
#include <functional>
#include <string>

#include "core/volume.hpp"
#include "io/scv_reader.hpp"
#include "io/zarr_codec.hpp"

namespace sparsecast {

struct ZarrExportOptions {
  int zarr_version = 2;  // 2: OME-NGFF 0.4 on Zarr v2; 3: OME-NGFF 0.5 on Zarr v3 with sharding
  Dims chunk{0, 0, 0};   // x, y, z voxels; 0 = the .scv brick shape (each chunk one brick)
  Dims shard{0, 0, 0};   // x, y, z voxels, a multiple of chunk (v3 only); 0 = 4 chunks per axis
  zarr::Codec codec;     // typesize is set from the voxel type
  uint32_t max_levels = 0;      // 0 = every level of the .scv
  bool replace_output = false;  // --force
  std::string name;             // multiscales name
  // Called from worker threads (serialised) with (voxel bytes done, total voxel bytes).
  std::function<void(uint64_t, uint64_t)> progress;
};

struct ZarrExportStats {
  uint32_t levels = 0;
  uint64_t chunks = 0, empty_chunks = 0;  // empty: all fill value, not stored
  uint64_t files = 0;                     // chunk or shard files
  uint64_t input_bytes = 0, output_bytes = 0;
};

// Checks the options against the file (chunk and shard shapes, codec for the version) and fills
// the defaults; throws Error. export_ome_zarr calls it too.
ZarrExportOptions resolve_zarr_options(const ScvReader& reader, ZarrExportOptions options);

// Writes the levels of `reader` as an OME-Zarr multiscales image (formats/ome-zarr.md) into the
// directory `output`, through a temporary sibling directory renamed at the end (nothing is left
// on an error or a signal). Chunks (v2) or shards (v3) are assembled from the bricks they overlap,
// encoded and written by TBB tasks, one unit per task: memory is a few units per thread.
ZarrExportStats export_ome_zarr(const ScvReader& reader, const std::string& output, const ZarrExportOptions& options);

}  // namespace sparsecast
