#include "core/volume.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "util/error.hpp"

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
    if (end == pos) throw Error("dimensions must look like WxHxD with positive integers, got '" + text + "'");
    // Digit by digit, stopping past 2^32 - 1: no digit count or conversion can wrap.
    uint64_t value = 0;
    for (size_t k = pos; k < end && value <= UINT32_MAX; ++k) value = value * 10 + uint64_t(text[k] - '0');
    if (value > UINT32_MAX)
      throw Error("dimension " + text.substr(pos, end - pos) + " in '" + text + "' is too large (at most 4294967295)");
    dims[i] = uint32_t(value);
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

void store_voxel(DenseVolume& v, size_t index, double value) {
  switch (v.info.type) {
    case VoxelType::UInt8: v.data[index] = uint8_t(value); break;
    case VoxelType::UInt16: { const uint16_t x = uint16_t(value); std::memcpy(&v.data[index * 2], &x, 2); break; }
    case VoxelType::Int16: { const int16_t x = int16_t(value); std::memcpy(&v.data[index * 2], &x, 2); break; }
    case VoxelType::Float32: { const float x = float(value); std::memcpy(&v.data[index * 4], &x, 4); break; }
  }
}

DenseVolume downsample_2x(const DenseVolume& v) {
  DenseVolume out;
  out.info = v.info;
  for (int a = 0; a < 3; ++a) out.info.dims[a] = v.info.dims[a] / 2 + v.info.dims[a] % 2;  // no d + 1 wrap
  out.info.spacing = v.info.spacing * 2.0;
  out.data.assign(out.info.byte_size(), 0);
  const auto& d = v.info.dims;
  size_t index = 0;
  for (uint32_t k = 0; k < out.info.dims[2]; ++k)
    for (uint32_t j = 0; j < out.info.dims[1]; ++j)
      for (uint32_t i = 0; i < out.info.dims[0]; ++i, ++index) {
        double sum = 0;
        for (uint32_t dz = 0; dz < 2; ++dz)
          for (uint32_t dy = 0; dy < 2; ++dy)
            for (uint32_t dx = 0; dx < 2; ++dx)
              sum += v.raw(std::min(2 * i + dx, d[0] - 1), std::min(2 * j + dy, d[1] - 1), std::min(2 * k + dz, d[2] - 1));
        store_voxel(out, index, v.info.type == VoxelType::Float32 ? sum / 8 : double(std::lround(sum / 8)));
      }
  return out;
}

DenseVolume quantize(const DenseVolume& v, VoxelType type, double lo, double hi) {
  if (type != VoxelType::UInt8 && type != VoxelType::UInt16) throw Error("quantize: uint8 or uint16 only");
  if (!(hi > lo)) throw Error("quantize: empty value range");
  DenseVolume out;
  out.info = v.info;
  out.info.type = type;
  out.data.assign(out.info.byte_size(), 0);
  const double top = type == VoxelType::UInt8 ? 255.0 : 65535.0;
  const auto& d = v.info.dims;
  size_t index = 0;
  for (uint32_t z = 0; z < d[2]; ++z)
    for (uint32_t y = 0; y < d[1]; ++y)
      for (uint32_t x = 0; x < d[0]; ++x, ++index) {
        const double value = v.raw(x, y, z);
        // NaN compares false both ways and lands on 0, the rule's "smallest finite value".
        const double q = value > lo ? std::min(std::round((value - lo) / (hi - lo) * top), top) : 0.0;
        store_voxel(out, index, q);
      }
  return out;
}

}  // namespace sparsecast
