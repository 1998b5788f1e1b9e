#pragma once
// On-disk structures of the .scv brick file; formats/scv.md is the specification.
#include <array>
#include <cstdint>
#include <cstring>

#include "core/volume.hpp"

namespace sparsecast::scv {

inline constexpr uint8_t kMagic[8] = {0x89, 'S', 'C', 'V', '\r', '\n', 0x1a, '\n'};
inline constexpr char kDirectoryMagic[8] = {'S', 'C', 'V', 'D', 'I', 'R', '0', '1'};
inline constexpr uint16_t kVersionMajor = 2;  // 2: CRCs cover the stored (compressed) bytes
inline constexpr uint16_t kVersionMinor = 0;
inline constexpr uint32_t kHeaderBytes = 136;
inline constexpr uint32_t kLevelRecordBytes = 72;
inline constexpr uint32_t kBrickEntryBytes = 32;
inline constexpr uint32_t kSummaryEntryBytes = 16;
inline constexpr unsigned kSummaryBlock = 4;

// Vulkan's standard sparse 3D block shape (64 KiB pages) for the voxel size.
Dims brick_shape_for(VoxelType type);

struct Header {
  VoxelType type = VoxelType::UInt8;
  Dims dims{};
  Dims brick{};
  uint32_t block_size = kSummaryBlock;
  uint32_t level_count = 1;
  Vec3 spacing{1, 1, 1};
  Vec3 origin{0, 0, 0};
  double value_min = 0, value_max = 0;
  uint64_t directory_offset = 0;
};

struct BrickEntry {
  uint64_t offset = 0;
  uint32_t bytes = 0;  // 0 = empty brick (all voxels equal min)
  uint32_t crc = 0;
  double min = 0, max = 0;
};

struct SummaryEntry {
  uint64_t offset = 0;
  uint32_t bytes = 0;
  uint32_t crc = 0;
};

struct Level {
  Dims dims{}, bricks{}, blocks{};
  uint64_t brick_index_offset = 0, summary_index_offset = 0;
  uint64_t raw_bytes = 0, compressed_bytes = 0;
  size_t brick_count() const { return size_t(bricks[0]) * bricks[1] * bricks[2]; }
};

// Little-endian field access (the project only targets little-endian hosts; a static_assert in
// scv_format.cpp checks it).
template <typename T>
void put(uint8_t* p, T v) { std::memcpy(p, &v, sizeof(T)); }
template <typename T>
T get(const uint8_t* p) { T v; std::memcpy(&v, p, sizeof(T)); return v; }

void encode_header(const Header& h, uint8_t out[kHeaderBytes]);
// Throws Error naming the file for a bad magic, version, size or CRC.
Header decode_header(const uint8_t in[kHeaderBytes], const std::string& path);

uint32_t crc32(const void* data, size_t bytes);

// Dimensions of level l + 1 from level l: ceil(d / 2).
Dims next_level_dims(const Dims& d);
// Number of levels: halve until one brick holds the level.
uint32_t level_count_for(const Dims& dims, const Dims& brick);

}  // namespace sparsecast::scv
