#pragma once
// One stored Zarr unit (a chunk, or an inner chunk of a shard) made voxels: its CRC-32C checked,
// decoded by zarr_codec, and a box of its elements converted (sample_format) into x-fastest
// voxels. The one place where a unit's strides and leading-axis position are applied, for the
// slab reader (zarr_source) and the in-place brick reader (zarr_bricks) alike.
#include <cstdint>
#include <string>
#include <vector>

#include "io/zarr_metadata.hpp"

namespace sparsecast::zarr {

// The spatial axes of an array and its position on the others (channel, time).
struct UnitAxes {
  int ax_x = 0, ax_y = 0, ax_z = -1;  // ax_z < 0 for a 2D array
  uint64_t base = 0;                  // the element offset of the leading axes' position in a unit
};
UnitAxes unit_axes(const ArrayMeta& m, const std::vector<uint64_t>& position, int ax_x, int ax_y, int ax_z);

// A box of a unit, in elements from the unit's origin, and where its voxels go: voxel (x, y, z)
// of the box at dst + ((z * rows_per_slice + y) * row_voxels + x) * voxel bytes (the box's own
// coordinates, from 0).
struct UnitBox {
  uint64_t x0 = 0, nx = 0, y0 = 0, ny = 0, z0 = 0, nz = 0;
  uint8_t* dst = nullptr;
  uint64_t row_voxels = 0, rows_per_slice = 0;
};

// Checks `stored`'s CRC-32C (where the array has one), decodes it (an Error naming `what` when it
// is corrupt) and writes the box's voxels, `voxel_bytes` each (the array's voxel type). The box must lie in
// the unit: then every element index is below unit_elements().
void decode_unit(const ArrayMeta& m, const UnitAxes& axes, size_t voxel_bytes, std::vector<uint8_t> stored,
                 const std::string& what, const UnitBox& box);

}  // namespace sparsecast::zarr
