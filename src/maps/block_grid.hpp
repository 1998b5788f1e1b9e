#pragma once
#include <cstdint>
#include <vector>

#include "core/transfer_function.hpp"
#include "core/render_settings.hpp"
#include "core/volume.hpp"

namespace sparsecast {

// The block grid of the occupancy and distance maps: d_M = max(1, floor(d / B)) per axis as in
// the paper (the max keeps volumes smaller than one block mappable). The last block along an
// axis also holds the d mod B remainder voxels, which is where Eqn 5's coordinate correction
// sends them (u_M = u / B, clamped to the last block).
struct BlockGrid {
  unsigned block = 4;
  Dims volume{};
  Dims map{};
  size_t block_count() const { return size_t(map[0]) * map[1] * map[2]; }
  // Inclusive voxel range of block b along axis a, including the one-voxel apron that the
  // trilinear footprint of any sample within half a voxel of the block can reach.
  // `apron` voxels beyond the block on each side (1: a trilinear footprint; 2 with gradients).
  void apron_range(int axis, uint32_t b, uint32_t& first, uint32_t& last, uint32_t apron = 1) const;
};
BlockGrid make_block_grid(const Dims& volume, unsigned block_size);  // throws for B not 1/2/4/8/16

// The block size of a dense volume's maps when none is given. On a CPU device (lavapipe) with
// skipping on: the smallest of 1, 2 and 4 whose map has at most kMaxAutoBlocks blocks and at
// most 512 blocks along z (the 8 octant maps of anisotropic skipping are stacked along z in
// one image, at most 4096 deep there). There a finer map costs a map read per block the ray
// enters, but leaves far fewer transparent samples inside occupied blocks: B = 1 gave
// 1.13-1.37x over B = 4 on the shared volumes (docs/benchmarks.md). Otherwise 4 (on GPUs the
// paper's choice; without skipping the maps are never read).
constexpr size_t kMaxAutoBlocks = size_t(1) << 24;  // ~10 bytes per block on the host: 160 MiB
unsigned auto_dense_block_size(const Dims& volume, bool cpu_device, bool skipping);

// Quantises a raw value range conservatively to 16 bits over [mapping.lo, mapping.hi].
uint32_t pack_block_range(double min_raw, double max_raw, const ValueMapping& mapping);

// Per-block min/max over block + apron, packed (see kBlockValueLevels), x fastest.
std::vector<uint32_t> compute_block_ranges(const DenseVolume& volume, const BlockGrid& grid,
                                           const ValueMapping& mapping);

// prefix[k] = number of table entries below k with alpha > 0 (kLutSize + 1 values).
std::vector<uint32_t> opacity_prefix(const std::vector<float>& lut);
// The prefix of the entries that a blend mode's samples can be changed by (SkipRule): opacity > 0
// (opacity_prefix), for MinIp opacity < 1, for Iso the entries from the rule's first_entry on.
// What occupancy, cells and needed bricks follow.
std::vector<uint32_t> skip_prefix(const std::vector<float>& lut, SkipRule rule);

// The first (upper = false: from a block's quantised min) or last (upper: from its max) table
// entry that interpolation between the block's values can touch, one entry wider each side
// against rounding (shaders/occupancy.comp's arithmetic).
uint32_t range_table_index(uint32_t quantised, bool upper);

// range_occupied(min | max << 16) = min <= max && at_max[max] > at_min[min]: the two prefix
// values, tabled per quantised value (kBlockValueLevels + 1 entries) with range_occupied's own
// arithmetic, so that tests made from them are the same bit for bit.
struct RangeTables {
  std::vector<uint32_t> at_min, at_max;
};
RangeTables range_tables(const std::vector<uint32_t>& prefix);

// CPU twin of the occupancy test of one packed range (shaders/occupancy.comp).
bool range_occupied(uint32_t packed_range, const std::vector<uint32_t>& prefix);

// CPU twin of shaders/occupancy.comp: 0 = occupied, 1 = empty (range_occupied per block, from
// two tables per quantised value; blocks in parallel). The second form fills `out` (resized),
// which the host map builder keeps between builds.
std::vector<uint8_t> occupancy_map(const std::vector<uint32_t>& block_ranges,
                                   const std::vector<uint32_t>& prefix);
void occupancy_map(const std::vector<uint32_t>& block_ranges, const std::vector<uint32_t>& prefix,
                   std::vector<uint8_t>& out);

// Several channels: ranges holds channel c's block ranges at [c n, (c + 1) n) and prefixes its
// opacity prefix at [c (kLutSize + 1), ...). A block is occupied (0) where every channel's range
// is resident (min <= max) and some channel's table has opacity in its range: a sample there may
// be visible in some channel, and elsewhere every channel's sample is exactly transparent.
// `masks` (when given, at most 8 channels): per block bit c set where channel c's table has
// opacity in its range (the channels a sample there must fetch; the others are exactly
// transparent there). A range of shader::kChannelAbsent (a streamed channel whose bricks are not
// bound there) counts as resident and transparent: that channel's bit stays clear, the others
// decide.
void occupancy_map_channels(const std::vector<uint32_t>& ranges, const std::vector<uint32_t>& prefixes,
                            std::vector<uint8_t>& out, std::vector<uint8_t>* masks = nullptr);

// Fraction of blocks that an occupancy map (0 = occupied) marks occupied.
double occupied_block_fraction(const std::vector<uint8_t>& occupancy);

// Brute-force Chebyshev distance (in blocks, clamped at 255) to the nearest occupied block, for
// tests only: O(blocks * occupied blocks).
std::vector<uint8_t> chebyshev_distance_brute_force(const std::vector<uint8_t>& occupancy,
                                                    const Dims& map);

// Fraction of voxels whose own value has non-zero opacity in the table.
double occupied_voxel_fraction(const DenseVolume& volume, const std::vector<float>& lut,
                               const ValueMapping& mapping);

}  // namespace sparsecast
