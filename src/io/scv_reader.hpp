#pragma once
#include "core/transfer_function.hpp"
#include <functional>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "core/channel.hpp"

#include <memory>
#include <mutex>

#include "core/volume.hpp"
#include "io/scv_format.hpp"

namespace sparsecast {

class ExternalBricks;  // io/zarr_bricks.hpp

// Reads a .scv brick file (formats/scv.md). Opening validates the header, the directory and every
// index against the file size; reading a brick verifies its size and CRC and names the brick on
// failure. A file holds channel_count() channels on one brick grid and pyramid; every read takes
// a trailing channel (default 0, so single-channel callers read as before) and throws Error for
// one out of range.
class ScvReader {
 public:
  // `eager_entries`: up to how many brick entries in all are read and checked at open (the tests
  // pass 0 to see the deferred path on a small file).
  explicit ScvReader(const std::string& path, uint64_t eager_entries = kEagerBrickEntries);
  ~ScvReader();
  ScvReader(const ScvReader&) = delete;
  ScvReader& operator=(const ScvReader&) = delete;

  static bool is_scv(const std::string& path);  // by the magic number

  const scv::Header& header() const { return header_; }
  const std::vector<scv::Level>& levels() const { return levels_; }
  // The bricks of one channel of a level (brick-number order). A file of at most
  // kEagerBrickEntries entries in all has them read and checked when opened; a larger one reads
  // and checks a level's entries when they are first asked for (thread-safe), so that opening
  // an 8192^3 file (9.6 M entries, 307 MB) reads none of them, and a renderer that draws level 1
  // never holds level 0's 8.4 M (a corrupt entry is then an Error from this call).
  const std::vector<scv::BrickEntry>& bricks(uint32_t level, uint32_t channel = 0) const;
  static constexpr uint64_t kEagerBrickEntries = uint64_t(1) << 20;  // 32 MB of index
  const std::string& metadata() const { return metadata_; }
  uint64_t file_bytes() const { return file_bytes_; }
  // An in-place index (header flag kFlagExternal): the Zarr store its external levels read, and
  // opening checked it against the index (a StaleIndex, io/zarr_bricks.hpp, when it changed).
  bool is_in_place() const { return header_.external; }
  const std::string& external_location() const;

  uint32_t channel_count() const { return header_.channels; }
  // channel_count() entries: the metadata's "channels", default entries where it says nothing
  // (scv::decode_channels; a bad entry fails the constructor).
  const std::vector<ChannelDisplay>& channels() const { return channels_; }
  // Smallest and largest finite value of a channel: for a single-channel file the header's range;
  // otherwise over the channel's level-0 brick entries whose bounds are finite (a brick holding a
  // non-finite voxel stores (-inf, +inf) and adds nothing), (0, 0) where none is.
  std::pair<double, double> channel_range(uint32_t c) const;

  // Voxels of brick (bx, by, bz) of a level, clipped shape, x fastest.
  std::vector<uint8_t> read_brick(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz, uint32_t channel = 0) const;
  // Bricks read together: those of one group (an in-place index's external level: one chunk; else
  // each brick its own) cost one read where read one after the other.
  uint64_t brick_group(uint32_t level, uint32_t brick) const;
  // The bricks (level, index x fastest) about to be read, in that order: for an in-place index of
  // a remote store their chunks' reads start ahead (ExternalBricks::prefetch), replacing the last
  // list; nothing for other files (their reads are local).
  void prefetch_bricks(const std::vector<std::pair<uint32_t, uint32_t>>& bricks) const;
  // Bounds the decoded chunks an in-place index keeps (default 256 MiB); nothing for other files.
  void set_chunk_cache_bytes(uint64_t bytes) const;
  // The slices [bz * S.z, ...) of one z-row of bricks, full level width (x fastest).
  std::vector<uint8_t> read_brick_slab(uint32_t level, uint32_t bz, uint32_t channel = 0) const;
  DenseVolume read_level(uint32_t level, uint32_t channel = 0) const;
  // Block summaries (min, max) per block of a level, as doubles, x fastest.
  std::vector<std::pair<double, double>> read_block_summaries(uint32_t level, uint32_t channel = 0) const;
  // The same, packed for the occupancy pass (pack_block_range over `mapping`): 4 bytes per block
  // instead of 16 (a 2048 x 2048 x 2612 level has 171 M blocks). Channel 0; another channel's at
  // the file's block size: read_block_ranges(level, mapping, header().block_size, channel) (a
  // trailing channel here would make a call with a block size read that channel instead).
  std::vector<uint32_t> read_block_ranges(uint32_t level, const ValueMapping& mapping) const;
  // The same merged into blocks of block_size (a multiple of the file's block size): each block's
  // range is the merge of the summary blocks that start in it, as the renderer's blocks are made
  // (sparse_block_ranges), so the result is what that makes from the full 4^3 summaries; the 4^3
  // array is never held (171 M blocks at 2048 x 2048 x 2612 are 684 MiB packed, 10.7 MiB at B = 16).
  // Summary layers are decoded in parallel (TBB).
  std::vector<uint32_t> read_block_ranges(uint32_t level, const ValueMapping& mapping, unsigned block_size,
                                          uint32_t channel = 0) const;
  // Calls f(block index, min, max) for every block of a level, layer by layer.
  void for_each_block_summary(uint32_t level, const std::function<void(size_t, double, double)>& f,
                              uint32_t channel = 0) const;
  // The same for one layer z of summary blocks (safe from several threads).
  void for_each_summary_in_layer(uint32_t level, uint32_t z, const std::function<void(size_t, double, double)>& f,
                                 uint32_t channel = 0) const;

 private:
  // `channel` if below channel_count(), else an Error naming the file and the count.
  uint32_t check_channel(uint32_t channel) const;
  const std::vector<scv::SummaryEntry>& summaries(uint32_t level, uint32_t channel) const {
    return summaries_.at(size_t(level) * header_.channels + check_channel(channel));
  }
  void read_at(uint64_t offset, void* dst, size_t bytes) const;
  // Voxel bytes of brick (bx, by, bz) of a level (clipped at the level's edge).
  uint64_t brick_voxel_bytes(const scv::Level& lv, uint32_t bx, uint32_t by, uint32_t bz) const;
  std::vector<uint8_t> decompress(uint64_t offset, uint32_t bytes, size_t expected, uint32_t crc,
                                  const std::string& what) const;
  // The same into buffers the caller reuses.
  void decompress_into(uint64_t offset, uint32_t bytes, size_t expected, uint32_t crc, const std::string& what,
                       std::vector<uint8_t>& packed, std::vector<uint8_t>& out) const;

  std::string path_;
  FILE* file_ = nullptr;
  uint64_t file_bytes_ = 0;
  scv::Header header_;
  std::vector<scv::Level> levels_;
  // Reads and checks the entries of bricks_[i] (level l, channel c) once.
  void load_bricks(uint32_t l, uint32_t c) const;
  // Per level and channel, at level * channels + channel; filled by load_bricks.
  mutable std::vector<std::vector<scv::BrickEntry>> bricks_;
  std::unique_ptr<std::once_flag[]> bricks_loaded_;
  std::vector<std::vector<scv::SummaryEntry>> summaries_;
  std::string metadata_;
  std::vector<ChannelDisplay> channels_;
  std::shared_ptr<const ExternalBricks> external_;  // the external levels' bricks (in-place indexes)
};

}  // namespace sparsecast
