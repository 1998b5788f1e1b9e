#include "core/voxel_type.hpp"

#include <limits>

#include "util/error.hpp"

namespace sparsecast {

size_t voxel_size(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return 1;
    case VoxelType::UInt16:
    case VoxelType::Int16: return 2;
    case VoxelType::Float32: return 4;
  }
  return 1;
}

std::string_view voxel_type_name(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return "uint8";
    case VoxelType::UInt16: return "uint16";
    case VoxelType::Int16: return "int16";
    case VoxelType::Float32: return "float32";
  }
  return "?";
}

VoxelType parse_voxel_type(std::string_view name) {
  if (name == "uint8" || name == "u8") return VoxelType::UInt8;
  if (name == "uint16" || name == "u16") return VoxelType::UInt16;
  if (name == "int16" || name == "i16") return VoxelType::Int16;
  if (name == "float32" || name == "f32" || name == "float") return VoxelType::Float32;
  throw Error("unknown voxel type '" + std::string(name) +
              "' (expected uint8, uint16, int16 or float32)");
}

double texel_value(VoxelType type, double raw) {
  switch (type) {
    case VoxelType::UInt8: return raw / 255.0;
    case VoxelType::UInt16: return raw / 65535.0;
    case VoxelType::Int16: return (raw + 32768.0) / 65535.0;
    case VoxelType::Float32: return raw;
  }
  return raw;
}

double raw_from_texel(VoxelType type, double texel) {
  switch (type) {
    case VoxelType::UInt8: return texel * 255.0;
    case VoxelType::UInt16: return texel * 65535.0;
    case VoxelType::Int16: return texel * 65535.0 - 32768.0;
    case VoxelType::Float32: return texel;
  }
  return texel;
}

std::pair<double, double> voxel_type_limits(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return {0.0, 255.0};
    case VoxelType::UInt16: return {0.0, 65535.0};
    case VoxelType::Int16: return {-32768.0, 32767.0};
    case VoxelType::Float32: return {-double(std::numeric_limits<float>::max()), double(std::numeric_limits<float>::max())};
  }
  return {0.0, 0.0};
}

}  // namespace sparsecast
