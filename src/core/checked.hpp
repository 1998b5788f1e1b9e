#pragma once
// Checked arithmetic for every size, count and offset computed from input (file headers, command
// lines, scene files). A number read from a file is believed only after it has passed through
// these: a product or sum that does not fit in 64 bits, or an offset + size that passes the end of
// the file, throws an Error that names the field, instead of wrapping to a small value that a
// later check would accept (a 2^64-byte volume "matching" an empty file).
#include <cstdint>
#include <limits>
#include <string>

#include "util/error.hpp"
#include "core/volume.hpp"

namespace sparsecast::checked {

// Largest byte count we accept for anything in memory or in a file: 2^62 keeps every later sum of
// two such counts (and an off_t) in range.
inline constexpr uint64_t kMaxBytes = uint64_t(1) << 62;

// a * b, or an Error "what is too large" when the product exceeds `limit`.
inline uint64_t mul(uint64_t a, uint64_t b, const std::string& what, uint64_t limit = kMaxBytes) {
  uint64_t r = 0;
  if (__builtin_mul_overflow(a, b, &r) || r > limit) throw Error(what + " is too large");
  return r;
}

// a + b, or an Error "what is too large".
inline uint64_t add(uint64_t a, uint64_t b, const std::string& what, uint64_t limit = kMaxBytes) {
  uint64_t r = 0;
  if (__builtin_add_overflow(a, b, &r) || r > limit) throw Error(what + " is too large");
  return r;
}

// Whether [offset, offset + size) lies within [0, end), without computing a sum that could wrap.
inline bool within(uint64_t offset, uint64_t size, uint64_t end) { return offset <= end && size <= end - offset; }

// ceil(a / b) for b > 0 without the (a + b - 1) that wraps for a near 2^32.
inline uint32_t ceil_div(uint32_t a, uint32_t b) { return a / b + (a % b != 0); }
inline uint64_t ceil_div(uint64_t a, uint64_t b) { return a / b + (a % b != 0); }

// Voxels and bytes of a volume, checked: an Error naming `what` (e.g. "'f.nrrd': sizes 1073741824^3")
// when W * H * D * voxel size exceeds kMaxBytes. After this passes, VolumeInfo::byte_size() and
// voxel_count() are exact.
inline uint64_t volume_bytes(const Dims& dims, VoxelType type, const std::string& what) {
  if (dims[0] == 0 || dims[1] == 0 || dims[2] == 0) throw Error(what + " has a zero dimension");
  const uint64_t slice = mul(uint64_t(dims[0]) * voxel_size(type), dims[1], what);
  return mul(slice, dims[2], what);
}

// Converts a value that must fit 32 bits.
inline uint32_t to_u32(uint64_t v, const std::string& what) {
  if (v > std::numeric_limits<uint32_t>::max()) throw Error(what + " is too large");
  return uint32_t(v);
}

}  // namespace sparsecast::checked
