#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>

namespace sparsecast {

enum class VoxelType : uint8_t { UInt8, UInt16, Int16, Float32 };

size_t voxel_size(VoxelType type);
std::string_view voxel_type_name(VoxelType type);
// Parses "uint8", "uint16", "int16", "float32" (also "u8", "u16", "i16", "f32"); throws Error.
VoxelType parse_voxel_type(std::string_view name);

// The smallest and largest value a voxel of the type holds (float32: the finite range).
std::pair<double, double> voxel_type_limits(VoxelType type);

// What a shader reads for a raw voxel value: the GPU stores uint8/uint16 as UNORM, int16 as UNORM
// after adding 32768 (so that the sparse page shape is that of 16-bit data and the mapping is
// exact), float32 as is. The reference renderer uses the same mapping in double.
double texel_value(VoxelType type, double raw);
// Inverse of texel_value: data value for a texel value.
double raw_from_texel(VoxelType type, double texel);

}  // namespace sparsecast
