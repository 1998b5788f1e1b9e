#include "io/scv_format.hpp"

#include <zlib.h>

#include <bit>

#include "core/error.hpp"

namespace sparsecast::scv {

static_assert(std::endian::native == std::endian::little, "the .scv code assumes a little-endian host");

Dims brick_shape_for(VoxelType type) {
  switch (voxel_size(type)) {
    case 1: return {64, 32, 32};
    case 2: return {32, 32, 32};
    default: return {32, 32, 16};
  }
}

uint32_t crc32(const void* data, size_t bytes) {
  uLong crc = ::crc32(0L, Z_NULL, 0);
  const auto* p = static_cast<const Bytef*>(data);
  while (bytes > 0) {
    const uInt chunk = uInt(std::min<size_t>(bytes, 1u << 30));
    crc = ::crc32(crc, p, chunk);
    p += chunk;
    bytes -= chunk;
  }
  return uint32_t(crc);
}

void encode_header(const Header& h, uint8_t out[kHeaderBytes]) {
  std::memset(out, 0, kHeaderBytes);
  std::memcpy(out, kMagic, 8);
  put<uint16_t>(out + 8, kVersionMajor);
  put<uint16_t>(out + 10, kVersionMinor);
  put<uint32_t>(out + 12, kHeaderBytes);
  put<uint32_t>(out + 16, uint32_t(h.type));
  for (int a = 0; a < 3; ++a) {
    put<uint32_t>(out + 20 + 4 * a, h.dims[a]);
    put<uint32_t>(out + 32 + 4 * a, h.brick[a]);
    put<double>(out + 56 + 8 * a, h.spacing[a]);
    put<double>(out + 80 + 8 * a, h.origin[a]);
  }
  put<uint32_t>(out + 44, h.block_size);
  put<uint32_t>(out + 48, h.level_count);
  put<uint32_t>(out + 52, 0);
  put<double>(out + 104, h.value_min);
  put<double>(out + 112, h.value_max);
  put<uint64_t>(out + 120, h.directory_offset);
  put<uint32_t>(out + 128, crc32(out, 128));
}

Header decode_header(const uint8_t in[kHeaderBytes], const std::string& path) {
  if (std::memcmp(in, kMagic, 8) != 0) throw Error("'" + path + "' is not a sparsecast brick file (bad magic)");
  const uint16_t major = get<uint16_t>(in + 8);
  if (major != kVersionMajor)
    throw Error("'" + path + "' is brick-file version " + std::to_string(major) + "." +
                std::to_string(get<uint16_t>(in + 10)) + "; this sparsecast reads version 1.x");
  if (get<uint32_t>(in + 12) != kHeaderBytes) throw Error("'" + path + "' has a bad header size");
  if (get<uint32_t>(in + 128) != crc32(in, 128)) throw Error("'" + path + "' has a corrupt header (CRC mismatch)");
  Header h;
  const uint32_t type = get<uint32_t>(in + 16);
  if (type > 3) throw Error("'" + path + "' has an unknown voxel type " + std::to_string(type));
  h.type = VoxelType(type);
  for (int a = 0; a < 3; ++a) {
    h.dims[a] = get<uint32_t>(in + 20 + 4 * a);
    h.brick[a] = get<uint32_t>(in + 32 + 4 * a);
    h.spacing[a] = get<double>(in + 56 + 8 * a);
    h.origin[a] = get<double>(in + 80 + 8 * a);
    if (h.dims[a] == 0 || h.brick[a] == 0 || h.brick[a] > 4096)
      throw Error("'" + path + "' has invalid dimensions or brick shape");
  }
  h.block_size = get<uint32_t>(in + 44);
  h.level_count = get<uint32_t>(in + 48);
  h.value_min = get<double>(in + 104);
  h.value_max = get<double>(in + 112);
  h.directory_offset = get<uint64_t>(in + 120);
  if (h.brick != brick_shape_for(h.type))
    throw Error("'" + path + "' has a brick shape that does not match its voxel type");
  if (h.block_size != kSummaryBlock) throw Error("'" + path + "' has an unsupported block size");
  if (h.level_count == 0 || h.level_count > 32) throw Error("'" + path + "' has an invalid level count");
  if (h.level_count != level_count_for(h.dims, h.brick))
    throw Error("'" + path + "' has a level count inconsistent with its dimensions");
  return h;
}

Dims next_level_dims(const Dims& d) { return {(d[0] + 1) / 2, (d[1] + 1) / 2, (d[2] + 1) / 2}; }

uint32_t level_count_for(const Dims& dims, const Dims& brick) {
  uint32_t levels = 1;
  Dims d = dims;
  while (d[0] > brick[0] || d[1] > brick[1] || d[2] > brick[2]) {
    d = next_level_dims(d);
    ++levels;
  }
  return levels;
}

}  // namespace sparsecast::scv
