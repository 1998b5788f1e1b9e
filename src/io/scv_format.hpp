#pragma once
// On-disk structures of the .scv brick file; formats/scv.md is the specification.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/channel.hpp"
#include "core/volume.hpp"

namespace sparsecast::scv {

inline constexpr uint8_t kMagic[8] = {0x89, 'S', 'C', 'V', '\r', '\n', 0x1a, '\n'};
inline constexpr char kDirectoryMagic[8] = {'S', 'C', 'V', 'D', 'I', 'R', '0', '1'};
inline constexpr uint16_t kVersionMajor = 2;  // 2: CRCs cover the stored (compressed) bytes
// A writer writes the lowest minor that describes its file: 1 (header flag kFlagMaxPyramid) for a
// single-channel file, so that those stay byte for byte what earlier writers made; 2 (header flag
// kFlagChannels, the channel count at offset 132) for C > 1 channels.
inline constexpr uint16_t kVersionMinor = 2;
inline constexpr uint16_t kVersionMinorSingleChannel = 1;
inline constexpr uint32_t kHeaderBytes = 136;
inline constexpr uint32_t kLevelRecordBytes = 72;
inline constexpr uint32_t kBrickEntryBytes = 32;
inline constexpr uint32_t kSummaryEntryBytes = 16;
inline constexpr unsigned kSummaryBlock = 4;

// Vulkan's standard sparse 3D block shape (64 KiB pages) for the voxel size.
Dims brick_shape_for(VoxelType type);

// How level l + 1 is made from level l's 2x2x2 voxels (header flags, bit 0).
enum class PyramidReduction : uint32_t { Mean = 0, Max = 1 };
inline constexpr uint32_t kFlagMaxPyramid = 1u;
// Bit 1: the file holds C >= 2 channels, C in the header's u32 at offset 132 (minor version 2).
// A reader that does not know the bit rejects the file (the unknown-flag rule): it would read
// channel 0's index as the whole level.
inline constexpr uint32_t kFlagChannels = 2u;
// Bit 2: an in-place index (minor version 3): the levels whose record has kLevelExternal keep
// their bricks in the external Zarr store that the metadata's "external" names (formats/scv.md).
// A reader that does not know the bit rejects the file rather than read payloads that are not there.
inline constexpr uint32_t kFlagExternal = 4u;
inline constexpr uint32_t kKnownFlags = kFlagMaxPyramid | kFlagChannels | kFlagExternal;
inline constexpr uint16_t kVersionMinorExternal = 3;
// Level record flags (the u32 at offset 36, reserved and 0 before minor 3).
inline constexpr uint32_t kLevelExternal = 1u;
inline constexpr uint32_t kKnownLevelFlags = kLevelExternal;
// The brick entry of an external brick whose chunk's stored size was not recorded (a remote
// store: its sizes are checked by the brick's CRC alone).
inline constexpr uint32_t kExternalSizeUnknown = UINT32_MAX;
PyramidReduction parse_pyramid_reduction(const std::string& text);  // "mean" or "max"; throws Error
const char* pyramid_reduction_name(PyramidReduction r);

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
  PyramidReduction pyramid = PyramidReduction::Mean;
  uint32_t channels = 1;  // 1..kMaxChannels; > 1 sets kFlagChannels
  bool external = false;  // kFlagExternal: an in-place index of a Zarr store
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
  uint32_t flags = 0;  // kLevelExternal: this level's bricks are read from the external store
  bool external() const { return flags & kLevelExternal; }
  // Bricks of one channel; a level's brick index holds channels x brick_count() entries, channel
  // after channel. Exact once check_level passed (the index of that many entries fits in the file).
  size_t brick_count() const { return size_t(bricks[0]) * bricks[1] * bricks[2]; }
};

// Every record of the file is encoded and decoded here and nowhere else (formats/scv.md gives
// the byte layout); a decoder's consistency checks sit beside it. The writer (convert) and the
// reader (ScvReader) only call these.
void encode_header(const Header& h, uint8_t out[kHeaderBytes]);
// Throws Error naming the file for a bad magic, version, size, CRC, or a field out of range
// (dims, brick shape, spacing, origin, value range, level count).
Header decode_header(const uint8_t in[kHeaderBytes], const std::string& path);

void encode_brick_entry(const BrickEntry& e, uint8_t out[kBrickEntryBytes]);
BrickEntry decode_brick_entry(const uint8_t in[kBrickEntryBytes]);
void encode_summary_entry(const SummaryEntry& e, uint8_t out[kSummaryEntryBytes]);
SummaryEntry decode_summary_entry(const uint8_t in[kSummaryEntryBytes]);
void encode_level(const Level& lv, uint8_t out[kLevelRecordBytes]);
Level decode_level(const uint8_t in[kLevelRecordBytes]);

// The directory: magic, level count, channel count, one level record per level, the metadata's
// place, a CRC.
struct Directory {
  std::vector<Level> levels;
  uint64_t metadata_offset = 0, metadata_bytes = 0;
  // The header's channel count again, at offset 12 (0 for one channel), where the directory's CRC
  // covers it: the reader requires the two to agree.
  uint32_t channels = 1;
};
inline constexpr uint64_t kMaxMetadataBytes = 16u << 20;
size_t directory_bytes(uint32_t level_count);
std::vector<uint8_t> encode_directory(const Directory& d);
// `in` holds directory_bytes(level_count) bytes; checks magic, count and CRC (not the levels:
// check_level does that against the header and the file).
Directory decode_directory(const uint8_t* in, uint32_t level_count, const std::string& path);

// What a level of a file with header h must look like: dims halved from the header's (ceil),
// bricks = ceil(dims / brick shape), blocks = max(1, dims / block size).
Level expected_level_shape(const Header& h, uint32_t level);
// Dimensions, brick and block counts as expected; both indexes (h.channels x bricks and
// h.channels x layers entries) within the file (computed without wrapping). Throws Error naming the file and the level.
void check_level(const Level& lv, const Header& h, uint32_t level, uint64_t file_bytes, const std::string& path);
// Payload within the file and no larger than zstd's bound for the brick's voxel bytes (so a
// forged size never makes the reader allocate more than the brick); min <= max. `what` names the
// brick ("brick (x, y, z) of level l").
// An external level's entries (`external`) have no payload in the file: bytes is the stored size
// of the Zarr chunk that holds the brick (kExternalSizeUnknown: not recorded), crc the CRC-32 of
// the brick's voxels; only min <= max is checked here.
void check_brick_entry(const BrickEntry& e, uint64_t voxel_bytes, uint64_t file_bytes, const std::string& path,
                       const std::string& what, bool external = false);
void check_summary_entry(const SummaryEntry& e, uint64_t chunk_bytes, uint64_t file_bytes, const std::string& path,
                         const std::string& what);

// Block-summary chunk: the decompressed payload of one z layer of a level's block summaries,
// blocks[0] x blocks[1] pairs (min, max), x fastest, each value one voxel of the file's type,
// little-endian. T is that type's C++ type (visit_voxel_type); a chunk is stored compressed (zstd)
// and named by its SummaryEntry. The converter and ScvReader encode and decode the pairs only here.
uint64_t summary_chunk_bytes(const Level& lv, VoxelType type);
std::string summary_chunk_name(uint32_t level, uint32_t layer);  // "block summaries of layer z of level l"
// Writes n pairs, pairs[2i] = min and pairs[2i + 1] = max of block i, to `out` (2 n values).
template <typename T>
void encode_summary_pairs(const T* pairs, size_t n, uint8_t* out);
// Reads n pairs from `in` (a row of a chunk whose size the decompression checked) into `pairs`.
// Throws Error naming the file and the chunk if a pair has min > max or a NaN (no writer makes
// one: every block holds a voxel, and non-finite voxels make (-inf, +inf)).
template <typename T>
void decode_summary_pairs(const uint8_t* in, size_t n, T* pairs, const std::string& path, uint32_t level,
                          uint32_t layer);

// Calls f(T{}) with T the C++ type of a value of `type` (voxels and block summaries), so that a
// loop is compiled per type.
template <typename F>
void visit_voxel_type(VoxelType type, F&& f) {
  switch (type) {
    case VoxelType::UInt8: f(uint8_t{}); break;
    case VoxelType::UInt16: f(uint16_t{}); break;
    case VoxelType::Int16: f(int16_t{}); break;
    case VoxelType::Float32: f(float{}); break;
  }
}

uint32_t crc32(const void* data, size_t bytes);

// The metadata's "channels": [{"name", "color": [r, g, b], "window": [lo, hi], "visible"}], one
// entry per channel ("color" and "window" left out where the channel has none). Encoded and
// decoded here only.
nlohmann::json encode_channels(const std::vector<ChannelDisplay>& channels);
// The channels of a file of `count` channels from its parsed metadata (null or an object): size
// `count` always, default entries where the metadata has no "channels". Throws Error naming the
// file for a "channels" that is not an array of `count` objects, a name that is not a string, a
// colour that is not three finite numbers in [0, 1], a window that is not two finite numbers
// lo < hi, or a "visible" that is not a boolean.
std::vector<ChannelDisplay> decode_channels(const nlohmann::json& metadata, uint32_t count, const std::string& path);

// The metadata's "external" of an in-place index (header flag kFlagExternal): the Zarr store the
// external levels read, and what the index was built from, for the staleness check.
struct ExternalLevel {
  uint32_t level = 0;       // the index's level (an external one)
  std::string array;        // the Zarr array's key in the store (directory or URL)
  std::string metadata_crc; // CRC-32 and size of the metadata files read ("crc32:bytes", hex)
  std::string chunk_sizes;  // CRC-32 of every chunk's stored size, "" where not recorded (remote)
};
struct External {
  std::string location;  // the dataset as opened: an absolute path or a URL
  std::vector<ExternalLevel> levels;
};
nlohmann::json encode_external(const External& e);
// Throws Error naming the file for a missing or malformed "external" (metadata: the parsed JSON).
External decode_external(const nlohmann::json& metadata, const std::string& path);

// Dimensions of level l + 1 from level l: ceil(d / 2), computed as d / 2 + d % 2 (d + 1 wraps
// for d = 2^32 - 1).
Dims next_level_dims(const Dims& d);
// Number of levels: halve until one brick holds the level.
uint32_t level_count_for(const Dims& dims, const Dims& brick);

}  // namespace sparsecast::scv
