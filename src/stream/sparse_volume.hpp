#pragma once
// SparseVolume: a brick file's residency on the device, in one room with the plan that decides
// it (stream_plan) and the engine that pages it (volume_stream). For the levels resident (the
// level drawn, then at most one coarser stand-in: a list, LevelResidency each) it keeps which
// bricks are resident and which failed, reads and decodes bricks (decode_brick), hands their
// texels to the renderer's ResidentLevel images, and derives the block ranges and the LOD map
// that the renderer's skip maps are built from, counting the blocks no level draws.
#include <atomic>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "io/scv_reader.hpp"
#include "maps/residency.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast {

// What a residency change did.
struct ResidencyStats {
  uint64_t bricks_bound = 0, bricks_unbound = 0, bytes_uploaded = 0;
  double bind_ms = 0, upload_ms = 0;  // host wall time
  bool direct = false;                // written through the mapping (see SparseImage::write_page)
  uint64_t bricks_failed = 0;         // could not be read (corrupt): left out, counted missing
  uint64_t coarse_bricks_failed = 0;  // of them, bricks of the coarse stand-in
  std::string first_error;
  // Accumulates another update: counts and times add up, the first error stays the first.
  void add(const ResidencyStats& s) {
    bricks_bound += s.bricks_bound;
    bricks_unbound += s.bricks_unbound;
    bytes_uploaded += s.bytes_uploaded;
    bind_ms += s.bind_ms;
    upload_ms += s.upload_ms;
    direct = direct || s.direct;
    bricks_failed += s.bricks_failed;
    coarse_bricks_failed += s.coarse_bricks_failed;
    if (first_error.empty()) first_error = s.first_error;
  }
};

// A coarser level that stands in wherever bricks of the level drawn are missing
// (multi-resolution; plan_multires): its resident bricks and, where the caller has them, its
// block summaries (empty: the file's 4^3 ones, read on upload).
struct CoarseStandIn {
  uint32_t level = 0;
  std::vector<uint8_t> resident;
  LevelSummaries summaries;
};

// A brick's texels, decoded ahead of its upload (by the streaming engine's workers, while frames
// render): read, CRC-checked, decompressed and prepared as the images hold them; `error` when it
// could not be read.
struct DecodedBrick {
  std::vector<uint8_t> texels;
  std::string error;
};
using DecodedBricks = std::unordered_map<uint64_t, DecodedBrick>;  // by brick_key
inline uint64_t brick_key(uint32_t level, uint32_t brick) { return uint64_t(level) << 32 | brick; }
// Safe from several threads (ScvReader reads with pread).
DecodedBrick decode_brick(const ScvReader& reader, uint32_t level, uint32_t brick);
// Several channels streamed (issue 28): brick slot c N + b (LevelResidency) is file channel
// channels[c]'s brick b; empty `channels`: channel 0, slot = brick. Non-finite floats are replaced
// by that channel's finite range (the dense path's rule for each channel).
DecodedBrick decode_brick(const ScvReader& reader, uint32_t level, uint32_t slot, const std::vector<uint32_t>& channels);

// Bytes a sparse volume holds besides the bricks: GPU maps (block ranges 4 B, occupancy, scratch,
// distance 1 B each, LOD map 1 B, per renderer block) and on the host the summary ranges (4 B per
// summary block: `summary_block`, the merged size, for the level drawn, `coarse_summary_block` for
// the stand-in) and the LOD map; with `octant_maps` (anisotropic skipping) 8 B more per renderer
// block; for budgets that must cover everything.
uint64_t sparse_overhead_bytes(const Dims& dims, unsigned block_size, bool multires, const Dims& coarse_dims,
                               unsigned summary_block = 4, unsigned coarse_summary_block = 4, bool octant_maps = false);

class SparseVolume {
 public:
  // `reader` must outlive the volume's use.
  SparseVolume(VolumeRenderer& renderer, const ScvReader& reader) : renderer_(renderer), reader_(reader) {}

  // Voxels beyond a block that samples read (Effects::apron_voxels): blocks whose apron of this
  // width touches a missing brick are marked not resident. Set before upload, and plan the
  // resident bricks with needed_bricks(..., the same apron).
  void set_apron(uint32_t voxels) { apron_ = voxels; }
  // The opacity prefix (opacity_prefix) of the table that the residency plan was made for: with a
  // stand-in, blocks empty at the fine level under it are not substituted (the dense image draws
  // nothing there; see multires_block_ranges). Empty: every non-resident block is substituted.
  // Set before upload, and again with each re-plan for a new table.
  void set_residency_prefix(std::vector<uint32_t> prefix) { prefix_ = std::move(prefix); }
  // The file's channels drawn, in order (issue 28), set before upload: more than one are stacked
  // in the level drawn (brick slots, see LevelResidency), with no stand-in; `prefix` above is then
  // one prefix per channel, one after another. Empty (the default): channel 0 alone.
  void set_channels(std::vector<uint32_t> channels) { channels_ = std::move(channels); }
  const std::vector<uint32_t>& channels() const { return channels_; }
  uint32_t drawn_channels() const { return channels_.empty() ? 1u : uint32_t(channels_.size()); }

  // Level `level` of the file with the bricks resident[i] != 0 bound and written; `split`
  // (plan_split) says how many images along z hold it; `coarse` (optional) a coarser level that
  // stands in. `summaries`: the level's block summaries packed over `mapping` where the caller has
  // them already (merged into blocks of at most the renderer's size); empty: the file's 4^3 ones,
  // read here. Call the renderer's set_lut after.
  ResidencyStats upload(uint32_t level, const ValueMapping& mapping, unsigned block_size,
                        const std::vector<uint8_t>& resident, const VolumeSplit& split = {true, 0, 1, {}},
                        const CoarseStandIn* coarse = nullptr, LevelSummaries summaries = {});
  // Binds and writes the bricks of level k (0: the level drawn, 1: the stand-in) that become
  // resident, unbinds those that no longer are (only the difference), re-derives the block ranges.
  // Call set_lut after to rebuild the maps. `decoded` (optional): texels decoded ahead; bricks
  // found there are not read from the file. Bricks that cannot be read are unbound again and
  // treated as missing.
  ResidencyStats update(size_t k, const std::vector<uint8_t>& resident, const DecodedBricks* decoded = nullptr);

  const std::vector<LevelResidency>& levels() const { return levels_; }
  // The level drawn and the stand-in (an empty one without), as residency sees them.
  const LevelResidency& drawn() const { return levels_.at(0); }
  const LevelResidency& stand_in() const {
    static const LevelResidency none;
    return multires() ? levels_[1] : none;
  }
  bool multires() const { return levels_.size() > 1; }
  // Level k's resident brick read back from its page (what the shader samples), for checks that
  // pages hold their bricks' bytes.
  std::vector<uint8_t> read_resident_brick(size_t k, uint32_t brick) const;
  // Blocks occupied at the fine level under the residency prefix that no level draws: holes in
  // the image. plan_stream promises 0; bricks that cannot be read make some.
  uint64_t uncovered_blocks() const { return uncovered_blocks_; }
  const std::vector<uint8_t>& lod_map() const { return lod_; }  // per renderer block, 1 = the stand-in
  uint64_t resident_bytes() const;  // every level
  uint64_t pool_bytes() const;      // device memory allocated for pages
  // Bricks that an update given `decoded` bricks still had to read from the file (I/O on the
  // caller's thread): 0 for a stream whose pumps only apply what its worker decoded.
  uint64_t synchronous_reads() const { return synchronous_reads_.load(); }

 private:
  struct Written {
    uint64_t bytes = 0;
    std::vector<uint32_t> failed;  // bricks that could not be read
    std::string first_error;
  };
  // Reads (where not decoded ahead), checks and writes bound bricks of level k, ~64 MiB at a time.
  ResidencyStats update_level(size_t k, const std::vector<uint8_t>& resident, const DecodedBricks* decoded);
  Written write_bricks(size_t k, const std::vector<uint32_t>& list, const DecodedBricks* decoded);
  void derive_ranges();  // block ranges (and LOD map) from every level; hands them to the renderer
  void count_uncovered(const std::vector<uint32_t>& ranges);

  VolumeRenderer& renderer_;
  const ScvReader& reader_;
  std::vector<LevelResidency> levels_;
  std::vector<uint8_t> lod_;
  uint32_t apron_ = 1;
  std::vector<uint32_t> prefix_;
  std::vector<uint32_t> channels_;
  uint64_t uncovered_blocks_ = 0;
  std::atomic<uint64_t> synchronous_reads_{0};
};

}  // namespace sparsecast
