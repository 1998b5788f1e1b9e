#pragma once
#include <array>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>

#include "core/vec.hpp"
#include "core/voxel_type.hpp"

namespace sparsecast {

using Dims = std::array<uint32_t, 3>;

struct VolumeInfo {
  Dims dims{0, 0, 0};
  VoxelType type = VoxelType::UInt8;
  Vec3 spacing{1, 1, 1};
  // World position of the corner of voxel (0, 0, 0) (NRRD `space origin`, NIfTI's offsets,
  // OME-Zarr translations), in the units of `spacing`; the .scv header's origin.
  Vec3 origin{0, 0, 0};

  size_t voxel_count() const { return size_t(dims[0]) * dims[1] * dims[2]; }
  size_t byte_size() const { return voxel_count() * voxel_size(type); }
  Vec3 extent() const { return mul(Vec3{double(dims[0]), double(dims[1]), double(dims[2])}, spacing); }
};

// A whole volume in host memory, x fastest, little-endian voxels as in a raw file.
struct DenseVolume {
  VolumeInfo info;
  std::vector<uint8_t> data;

  // The raw value of voxel (x, y, z) as a double.
  double raw(size_t x, size_t y, size_t z) const {
    const size_t index = (z * info.dims[1] + y) * info.dims[0] + x;
    switch (info.type) {
      case VoxelType::UInt8: return data[index];
      case VoxelType::UInt16: { uint16_t v; std::memcpy(&v, &data[index * 2], 2); return v; }
      case VoxelType::Int16: { int16_t v; std::memcpy(&v, &data[index * 2], 2); return v; }
      case VoxelType::Float32: { float v; std::memcpy(&v, &data[index * 4], 4); return v; }
    }
    return 0;
  }
};

// Stores `value` at voxel `index` (x fastest), converted to the volume's type (no rounding or
// clamping: the caller gives a representable value).
void store_voxel(DenseVolume& volume, size_t index, double value);

// The next pyramid level as formats/scv.md defines it: dims ceil(d / 2), each voxel the mean of
// the 2x2x2 voxels below it (indices clamped to the level), integers rounded half away from zero.
DenseVolume downsample_2x(const DenseVolume& volume);

// The volume at a lower precision: value v -> round((v - lo) / (hi - lo) * max) clamped to
// [0, max] of `type` (uint8 or uint16), so that the data range [lo, hi] maps onto the full range.
DenseVolume quantize(const DenseVolume& volume, VoxelType type, double lo, double hi);

// The documented rule for float voxels that are NaN or +-Inf: NaN and -Inf become the smallest
// finite value, +Inf the largest (0 when there is no finite value). Returns how many changed.
size_t replace_non_finite(DenseVolume& volume);

// Minimum and maximum finite value of the voxels.
std::pair<double, double> value_range(const DenseVolume& volume);

// "WxHxD" -> dims; throws Error for malformed or zero sizes.
Dims parse_dims(const std::string& text);
std::string format_dims(const Dims& dims);

}  // namespace sparsecast
