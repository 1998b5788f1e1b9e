#pragma once
// `convert` and `export` as typed jobs: what the command line parses its options into and what
// the Python module (python/) builds from keyword arguments, one implementation of each. The
// jobs check everything up front, write through a temporary (util/atomic_file) and print nothing;
// an exception thrown by a progress callback stops the job and leaves no output.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "convert/brick_converter.hpp"
#include "convert/zarr_writer.hpp"
#include "core/volume.hpp"
#include "io/raw_volume.hpp"
#include "convert/parallel_convert.hpp"

namespace sparsecast::app {

struct ConvertJob {
  // One input (every channel of it, or `raw.channel`), or several: one channel each.
  std::vector<std::string> inputs;
  std::string output;
  RawReadOptions raw;              // dims, type, channel, timepoint, level, allow_truncated
  std::optional<Vec3> spacing;     // overrides the input's (positive)
  bool force = false;              // replace an existing output
  int zstd_level = 3;              // 1..19
  scv::PyramidReduction pyramid = scv::PyramidReduction::Mean;
  // (slices done, total slices) after each level-0 slab, over all channels, on the calling thread.
  std::function<void(uint32_t, uint32_t)> progress;
  std::function<void(const VolumeInfo&, uint32_t channels)> opened;  // the inputs opened, before any work
};

struct ConvertResult {
  ConvertStats stats;
  VolumeInfo info;        // channel 0's dimensions and type
  uint32_t channels = 1;
  // Under mpirun (util/mpi.hpp), on rank 0: every rank's figures (--stats); empty otherwise.
  std::vector<RankFigures> ranks;
};
// Started by mpirun with several ranks, every rank runs it (convert_channels_to_scv_ranks); the
// stats are rank 0's to report.
ConvertResult run_convert_job(const ConvertJob& job);
// What a convert turns into channels (every channel of its one input unless raw.channel picks one,
// or one channel per input, named after its file), opening them; `info` gets channel 0's
// dimensions and type. Export's scratch convert uses it too.
ChannelInputs channel_inputs(const ConvertJob& job, VolumeInfo& info);
// A channel's name from its input's file name: the name without its volume extensions
// ("nuclei.ome.tif" and "nuclei.nii.gz" are "nuclei").
std::string file_stem(std::string path);

struct ExportJob {
  std::string input, output;
  std::string format;  // "raw", "ome-zarr", or empty: ome-zarr for a .zarr name, else raw
  uint32_t level = 0;  // raw: the pyramid level
  // OME-Zarr: every field as `export --help` describes it; empty/0: the defaults.
  int zarr_version = 2;
  Dims chunk{0, 0, 0}, shard{0, 0, 0};
  std::string compressor;  // blosc, zstd, zlib, gzip, none; empty: v2 blosc, v3 zstd
  std::optional<int> clevel;
  uint32_t levels = 0;     // 0: every level
  std::string name;        // empty: the input's file name
  bool force = false;
  // (voxel bytes done, total voxel bytes); OME-Zarr calls it from worker threads, serialised.
  std::function<void(uint64_t, uint64_t)> progress;
};

struct ExportResult {
  bool zarr = false;
  std::string output, compressor;  // the path written (trailing slashes stripped); the codec used
  ZarrExportStats zarr_stats;      // OME-Zarr
  Dims dims{0, 0, 0};              // raw: the level's dimensions
  VoxelType type = VoxelType::UInt8;
  uint32_t channels = 1;
};
ExportResult run_export_job(const ExportJob& job);

}  // namespace sparsecast::app
