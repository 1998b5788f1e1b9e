#pragma once
// The cell map (issue 14): empty-space skipping at the resolution of the trilinear cell, for
// small dense volumes. A cell is the cube between the centres of texels i and i + 1 per axis
// (upper corners clamped to d - 1, as both filters clamp); cell i holds every sample whose
// x = u - 0.5 (clamped to [0, d - 1]) has floor(x) = i. It is visible when the table has opacity
// anywhere in its 8 corners' value range: the block occupancy test of block_grid.hpp applied to
// the corners instead of a block's apron (same quantisation, same one-entry widening against
// rounding). Every value a sample in the cell can take (the exact mode's float trilinear mix, a
// device filter's blend of the same 8 texels with non-negative weights) lies in that range, so
// a sample in an invisible cell is exactly transparent. The ray caster reads, with each occupied
// block it enters, the bits of the cells its samples fall in (block_cell_masks) and steps over
// the samples of transparent cells without fetching them: the image stays the same bit for
// bit, with a fraction of the samples (the king snake's default view: 3.8 instead of 17 per ray).
#include <cstdint>
#include <vector>

#include "core/transfer_function.hpp"
#include "core/volume.hpp"

namespace sparsecast {

// Integer voxel types (a table per stored value); float volumes have no cell map.
bool cell_map_supported(VoxelType type);

// The cells' occupancy (0 = visible, 1 = transparent, one byte per cell, d per axis, x fastest)
// of `volume` under the table whose opacity prefix (opacity_prefix) is `prefix`, with the
// volume's value `mapping`; fills `out` (resized). Cells in parallel.
void cell_occupancy(const DenseVolume& volume, const ValueMapping& mapping, const std::vector<uint32_t>& prefix,
                    std::vector<uint8_t>& out);

// Per block of `grid` (B = 4 only), the visibility of the 5^3 cells that samples in the block can
// fall in (cells 4 b - 1 .. 4 b + 3 per axis; a sample at u in block b has floor(u - 0.5) there,
// except in the last block along an axis, which also holds the d mod 4 remainder voxels and
// whose samples beyond the 5 cells are fetched as usual): bit lx + 5 ly + 25 lz (l = cell - 4 b + 1)
// of 4 words per block (RGBA32_UINT), set when the cell is visible (cells outside the volume:
// clear, never tested). From cell_occupancy's bytes.
void block_cell_masks(const std::vector<uint8_t>& cells, const Dims& volume, const Dims& map, std::vector<uint32_t>& out);

// One cell's visibility by the definition (its 8 corners' raw range through pack_block_range
// and range_occupied), for tests.
bool cell_visible_reference(const DenseVolume& volume, const ValueMapping& mapping, const std::vector<uint32_t>& prefix,
                            uint32_t x, uint32_t y, uint32_t z);

}  // namespace sparsecast
