#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "core/voxel_type.hpp"

namespace sparsecast {

// The scalar sample types that input formats (NIfTI, Zarr, TIFF) store, and how each is kept in a
// .scv file, whose voxels are uint8, uint16, int16 or float32 (VoxelType). One place for the
// widening rules, so that every reader converts the same way.
enum class SampleType : uint8_t { U8, I8, U16, I16, U32, I32, F32, F64 };

struct SampleFormat {
  SampleType type = SampleType::U8;
  bool big_endian = false;
};

size_t sample_size(SampleType type);
std::string_view sample_type_name(SampleType type);  // "uint8", "int8", ..., "float64"

// The voxel type a sample type is stored as: uint8, uint16, int16 and float32 as they are; int8
// as int16 (exact); uint32, int32 and float64 as float32, rounded to nearest (exact for integers
// of magnitude at most 2^24; float64 beyond float32's range becomes +-Inf, which the converter
// then replaces by its documented non-finite rule).
VoxelType voxel_type_for(SampleType type);
// True where voxel_type_for keeps every value of the type exactly.
bool converts_exactly(SampleType type);
// The sample type that is the voxel type itself.
SampleType sample_type_of(VoxelType type);

// Converts `count` samples at `src` (in `format`, unaligned) to voxel_type_for(format.type) at
// `dst` (little-endian, as in a raw file). `src` and `dst` may be the same buffer only when the
// sizes are equal (uint8/int16/uint16/float32 samples, endianness swapped in place).
void convert_samples(const SampleFormat& format, const uint8_t* src, size_t count, uint8_t* dst);

// The same, then `slope * v + intercept` in double, stored as float32 (NIfTI's scl_slope and
// scl_inter; both finite): `dst` holds count * 4 bytes. Returns the first finite sample whose
// scaled value overflows float32 (stored as +-inf), if any.
std::optional<double> convert_samples_scaled(const SampleFormat& format, const uint8_t* src, size_t count,
                                             double slope, double intercept, uint8_t* dst);

}  // namespace sparsecast
