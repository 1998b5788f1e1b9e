#include "io/sample_format.hpp"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>

namespace sparsecast {
namespace {

template <class T>
T load(const uint8_t* p, bool big_endian) {
  using U = std::conditional_t<sizeof(T) == 1, uint8_t,
            std::conditional_t<sizeof(T) == 2, uint16_t, std::conditional_t<sizeof(T) == 4, uint32_t, uint64_t>>>;
  U u;
  std::memcpy(&u, p, sizeof u);
  if (big_endian) {  // std::byteswap is C++23
    if constexpr (sizeof(T) == 2) u = __builtin_bswap16(u);
    if constexpr (sizeof(T) == 4) u = __builtin_bswap32(u);
    if constexpr (sizeof(T) == 8) u = __builtin_bswap64(u);
  }
  return std::bit_cast<T>(u);
}

template <class T>
void store(uint8_t* p, T v) {
  std::memcpy(p, &v, sizeof v);
}

// Visits the sample at `p` as its C++ type.
template <class F>
void with_sample(SampleType type, F&& f) {
  switch (type) {
    case SampleType::U8: f(uint8_t{}); return;
    case SampleType::I8: f(int8_t{}); return;
    case SampleType::U16: f(uint16_t{}); return;
    case SampleType::I16: f(int16_t{}); return;
    case SampleType::U32: f(uint32_t{}); return;
    case SampleType::I32: f(int32_t{}); return;
    case SampleType::F32: f(float{}); return;
    case SampleType::F64: f(double{}); return;
  }
}

// float64 beyond float32's range saturates to +-Inf explicitly (IEEE's rounding, spelled out, so
// that no conversion is out of range); NaN stays NaN.
template <class T>
float to_float(T v) {
  if constexpr (std::is_same_v<T, double>) {
    if (v > double(std::numeric_limits<float>::max())) return std::numeric_limits<float>::infinity();
    if (v < -double(std::numeric_limits<float>::max())) return -std::numeric_limits<float>::infinity();
  }
  return float(v);
}

}  // namespace

size_t sample_size(SampleType type) {
  switch (type) {
    case SampleType::U8: case SampleType::I8: return 1;
    case SampleType::U16: case SampleType::I16: return 2;
    case SampleType::U32: case SampleType::I32: case SampleType::F32: return 4;
    case SampleType::F64: return 8;
  }
  return 1;
}

std::string_view sample_type_name(SampleType type) {
  switch (type) {
    case SampleType::U8: return "uint8";
    case SampleType::I8: return "int8";
    case SampleType::U16: return "uint16";
    case SampleType::I16: return "int16";
    case SampleType::U32: return "uint32";
    case SampleType::I32: return "int32";
    case SampleType::F32: return "float32";
    case SampleType::F64: return "float64";
  }
  return "?";
}

VoxelType voxel_type_for(SampleType type) {
  switch (type) {
    case SampleType::U8: return VoxelType::UInt8;
    case SampleType::I8: case SampleType::I16: return VoxelType::Int16;
    case SampleType::U16: return VoxelType::UInt16;
    default: return VoxelType::Float32;
  }
}

bool converts_exactly(SampleType type) {
  return type != SampleType::U32 && type != SampleType::I32 && type != SampleType::F64;
}

SampleType sample_type_of(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return SampleType::U8;
    case VoxelType::UInt16: return SampleType::U16;
    case VoxelType::Int16: return SampleType::I16;
    case VoxelType::Float32: return SampleType::F32;
  }
  return SampleType::U8;
}

void convert_samples(const SampleFormat& format, const uint8_t* src, size_t count, uint8_t* dst) {
  const size_t in = sample_size(format.type);
  const VoxelType out_type = voxel_type_for(format.type);
  if (!format.big_endian && sample_type_of(out_type) == format.type) {
    if (src != dst) std::memmove(dst, src, count * in);
    return;
  }
  const size_t out = voxel_size(out_type);
  with_sample(format.type, [&]<class T>(T) {
    for (size_t i = 0; i < count; ++i) {
      const T v = load<T>(src + i * in, format.big_endian);
      // In place only when in == out, so reading sample i before writing it is enough.
      if (out_type == VoxelType::Float32) store(dst + i * out, to_float(v));
      else if (out_type == VoxelType::Int16) store(dst + i * out, int16_t(v));
      else if (out_type == VoxelType::UInt16) store(dst + i * out, uint16_t(v));
      else store(dst + i * out, uint8_t(v));
    }
  });
}

std::optional<double> convert_samples_scaled(const SampleFormat& format, const uint8_t* src, size_t count,
                                             double slope, double intercept, uint8_t* dst) {
  const size_t in = sample_size(format.type);
  std::optional<double> overflow;
  with_sample(format.type, [&]<class T>(T) {
    for (size_t i = 0; i < count; ++i) {
      const double x = double(load<T>(src + i * in, format.big_endian));
      const float v = to_float(slope * x + intercept);
      // slope and intercept are finite and every sample is at most 1.8e308, so slope * x +
      // intercept is infinite or past float32 (to_float gives +-inf) only where it does not fit
      // float32: an infinity from a finite sample is an overflow, one from an infinite sample is data.
      if (std::isinf(v) && std::isfinite(x) && !overflow) overflow = x;
      store(dst + i * 4, v);
    }
  });
  return overflow;
}

}  // namespace sparsecast
