#include "core/volume.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "core/error.hpp"

namespace sparsecast {

std::pair<double, double> value_range(const DenseVolume& volume) {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  const size_t n = volume.info.voxel_count();
  const auto scan = [&](auto* typed) {
    for (size_t i = 0; i < n; ++i) {
      const double v = double(typed[i]);
      if (!std::isfinite(v)) continue;
      lo = std::fmin(lo, v);
      hi = std::fmax(hi, v);
    }
  };
  switch (volume.info.type) {
    case VoxelType::UInt8: scan(volume.data.data()); break;
    case VoxelType::UInt16: scan(reinterpret_cast<const uint16_t*>(volume.data.data())); break;
    case VoxelType::Int16: scan(reinterpret_cast<const int16_t*>(volume.data.data())); break;
    case VoxelType::Float32: scan(reinterpret_cast<const float*>(volume.data.data())); break;
  }
  if (lo > hi) return {0.0, 0.0};  // no finite voxel
  return {lo, hi};
}

size_t replace_non_finite(DenseVolume& volume) {
  if (volume.info.type != VoxelType::Float32) return 0;
  const auto [lo, hi] = value_range(volume);
  float* voxels = reinterpret_cast<float*>(volume.data.data());
  size_t replaced = 0;
  for (size_t i = 0; i < volume.info.voxel_count(); ++i) {
    if (std::isfinite(voxels[i])) continue;
    voxels[i] = float(voxels[i] > 0 ? hi : lo);  // +Inf -> max; NaN, -Inf -> min
    ++replaced;
  }
  return replaced;
}

Dims parse_dims(const std::string& text) {
  Dims dims{};
  size_t pos = 0;
  for (int i = 0; i < 3; ++i) {
    size_t end = pos;
    while (end < text.size() && std::isdigit(static_cast<unsigned char>(text[end]))) ++end;
    if (end == pos || end - pos > 9)
      throw Error("dimensions must look like WxHxD with positive integers, got '" + text + "'");
    dims[i] = uint32_t(std::stoul(text.substr(pos, end - pos)));
    if (dims[i] == 0) throw Error("dimensions must be positive, got '" + text + "'");
    pos = end;
    if (i < 2) {
      if (pos >= text.size() || (text[pos] != 'x' && text[pos] != 'X'))
        throw Error("dimensions must look like WxHxD, got '" + text + "'");
      ++pos;
    }
  }
  if (pos != text.size()) throw Error("dimensions must look like WxHxD, got '" + text + "'");
  return dims;
}

std::string format_dims(const Dims& dims) {
  return std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" + std::to_string(dims[2]);
}

}  // namespace sparsecast
