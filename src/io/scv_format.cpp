#include "io/scv_format.hpp"

#include <zlib.h>
#include <zstd.h>

#include <bit>
#include <cmath>
#include <cstring>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast::scv {

static_assert(std::endian::native == std::endian::little, "the .scv code assumes a little-endian host");

namespace {

// Little-endian field access: on the little-endian hosts asserted above a field's bytes are the
// value's own, so a memcpy (any alignment) is the whole encoding.
template <typename T>
void put(uint8_t* p, T v) { std::memcpy(p, &v, sizeof(T)); }
template <typename T>
T get(const uint8_t* p) { T v; std::memcpy(&v, p, sizeof(T)); return v; }

}  // namespace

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
  put<uint16_t>(out + 10, h.external ? kVersionMinorExternal : h.channels > 1 ? kVersionMinor : kVersionMinorSingleChannel);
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
  put<uint32_t>(out + 52, (h.pyramid == PyramidReduction::Max ? kFlagMaxPyramid : 0u) |
                              (h.channels > 1 ? kFlagChannels : 0u) | (h.external ? kFlagExternal : 0u));
  put<double>(out + 104, h.value_min);
  put<double>(out + 112, h.value_max);
  put<uint64_t>(out + 120, h.directory_offset);
  put<uint32_t>(out + 128, crc32(out, 128));
  put<uint32_t>(out + 132, h.channels > 1 ? h.channels : 0u);  // after the CRC: offset 132 was reserved
}

Header decode_header(const uint8_t in[kHeaderBytes], const std::string& path) {
  if (std::memcmp(in, kMagic, 8) != 0) throw Error("'" + path + "' is not a sparsecast brick file (bad magic)");
  const uint16_t major = get<uint16_t>(in + 8);
  if (major != kVersionMajor)
    throw Error("'" + path + "' is brick-file version " + std::to_string(major) + "." +
                std::to_string(get<uint16_t>(in + 10)) + "; this sparsecast reads version " + std::to_string(kVersionMajor) + ".x");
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
  const uint32_t flags = get<uint32_t>(in + 52);
  if (flags & ~kKnownFlags)
    throw Error("'" + path + "' has unknown header flags (" + std::to_string(flags) + "); it was written by a newer sparsecast");
  h.pyramid = (flags & kFlagMaxPyramid) ? PyramidReduction::Max : PyramidReduction::Mean;
  h.external = flags & kFlagExternal;
  if (flags & kFlagChannels) {
    // Outside the header's CRC (offset 132 was reserved, and bytes 0..127 are what minor 1
    // checksums): checked for range here, and equal to the directory's copy (under its CRC) by
    // decode_directory's caller.
    h.channels = get<uint32_t>(in + 132);
    if (h.channels < 2 || h.channels > kMaxChannels)
      throw Error("'" + path + "' has an invalid channel count " + std::to_string(h.channels) + " (2.." +
                  std::to_string(kMaxChannels) + " with header flag 2)");
  }
  h.block_size = get<uint32_t>(in + 44);
  h.level_count = get<uint32_t>(in + 48);
  h.value_min = get<double>(in + 104);
  h.value_max = get<double>(in + 112);
  h.directory_offset = get<uint64_t>(in + 120);
  const auto finite_positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!finite_positive(h.spacing[0]) || !finite_positive(h.spacing[1]) || !finite_positive(h.spacing[2]))
    throw Error("'" + path + "' has an invalid spacing (each must be finite and > 0)");
  if (!std::isfinite(h.origin[0]) || !std::isfinite(h.origin[1]) || !std::isfinite(h.origin[2]))
    throw Error("'" + path + "' has a non-finite origin");
  if (!std::isfinite(h.value_min) || !std::isfinite(h.value_max) || h.value_min > h.value_max)
    throw Error("'" + path + "' has an invalid value range (min > max or not finite)");
  checked::volume_bytes(h.dims, h.type, "'" + path + "': volume " + format_dims(h.dims));
  if (h.brick != brick_shape_for(h.type))
    throw Error("'" + path + "' has a brick shape that does not match its voxel type");
  if (h.block_size != kSummaryBlock) throw Error("'" + path + "' has an unsupported block size");
  if (h.level_count == 0 || h.level_count > 32) throw Error("'" + path + "' has an invalid level count");
  if (h.level_count != level_count_for(h.dims, h.brick))
    throw Error("'" + path + "' has a level count inconsistent with its dimensions");
  return h;
}

PyramidReduction parse_pyramid_reduction(const std::string& text) {
  if (text == "mean") return PyramidReduction::Mean;
  if (text == "max") return PyramidReduction::Max;
  throw Error("--pyramid must be mean or max, not '" + text + "'");
}

const char* pyramid_reduction_name(PyramidReduction r) { return r == PyramidReduction::Max ? "max" : "mean"; }

Dims next_level_dims(const Dims& d) { return {d[0] / 2 + d[0] % 2, d[1] / 2 + d[1] % 2, d[2] / 2 + d[2] % 2}; }

void encode_brick_entry(const BrickEntry& e, uint8_t out[kBrickEntryBytes]) {
  put<uint64_t>(out, e.offset);
  put<uint32_t>(out + 8, e.bytes);
  put<uint32_t>(out + 12, e.crc);
  put<double>(out + 16, e.min);
  put<double>(out + 24, e.max);
}

BrickEntry decode_brick_entry(const uint8_t in[kBrickEntryBytes]) {
  return {get<uint64_t>(in), get<uint32_t>(in + 8), get<uint32_t>(in + 12), get<double>(in + 16), get<double>(in + 24)};
}

void encode_summary_entry(const SummaryEntry& e, uint8_t out[kSummaryEntryBytes]) {
  put<uint64_t>(out, e.offset);
  put<uint32_t>(out + 8, e.bytes);
  put<uint32_t>(out + 12, e.crc);
}

SummaryEntry decode_summary_entry(const uint8_t in[kSummaryEntryBytes]) {
  return {get<uint64_t>(in), get<uint32_t>(in + 8), get<uint32_t>(in + 12)};
}

void encode_level(const Level& lv, uint8_t out[kLevelRecordBytes]) {
  std::memset(out, 0, kLevelRecordBytes);
  for (int a = 0; a < 3; ++a) {
    put<uint32_t>(out + 4 * a, lv.dims[a]);
    put<uint32_t>(out + 12 + 4 * a, lv.bricks[a]);
    put<uint32_t>(out + 24 + 4 * a, lv.blocks[a]);
  }
  put<uint32_t>(out + 36, lv.flags);
  put<uint64_t>(out + 40, lv.brick_index_offset);
  put<uint64_t>(out + 48, lv.summary_index_offset);
  put<uint64_t>(out + 56, lv.raw_bytes);
  put<uint64_t>(out + 64, lv.compressed_bytes);
}

Level decode_level(const uint8_t in[kLevelRecordBytes]) {
  Level lv;
  for (int a = 0; a < 3; ++a) {
    lv.dims[a] = get<uint32_t>(in + 4 * a);
    lv.bricks[a] = get<uint32_t>(in + 12 + 4 * a);
    lv.blocks[a] = get<uint32_t>(in + 24 + 4 * a);
  }
  lv.flags = get<uint32_t>(in + 36);
  lv.brick_index_offset = get<uint64_t>(in + 40);
  lv.summary_index_offset = get<uint64_t>(in + 48);
  lv.raw_bytes = get<uint64_t>(in + 56);
  lv.compressed_bytes = get<uint64_t>(in + 64);
  return lv;
}

size_t directory_bytes(uint32_t level_count) { return 16 + size_t(kLevelRecordBytes) * level_count + 20; }

std::vector<uint8_t> encode_directory(const Directory& d) {
  const uint32_t L = uint32_t(d.levels.size());
  std::vector<uint8_t> out(directory_bytes(L), 0);
  std::memcpy(out.data(), kDirectoryMagic, 8);
  put<uint32_t>(&out[8], L);
  put<uint32_t>(&out[12], d.channels > 1 ? d.channels : 0u);  // reserved (0) before minor 2
  for (uint32_t l = 0; l < L; ++l) encode_level(d.levels[l], &out[16 + size_t(kLevelRecordBytes) * l]);
  const size_t tail = 16 + size_t(kLevelRecordBytes) * L;
  put<uint64_t>(&out[tail], d.metadata_offset);
  put<uint64_t>(&out[tail + 8], d.metadata_bytes);
  put<uint32_t>(&out[tail + 16], crc32(out.data(), tail + 16));
  return out;
}

Directory decode_directory(const uint8_t* in, uint32_t level_count, const std::string& path) {
  if (std::memcmp(in, kDirectoryMagic, 8) != 0 || get<uint32_t>(in + 8) != level_count)
    throw Error("'" + path + "' has a corrupt directory");
  const size_t tail = 16 + size_t(kLevelRecordBytes) * level_count;
  if (get<uint32_t>(in + tail + 16) != crc32(in, tail + 16))
    throw Error("'" + path + "' has a corrupt directory (CRC mismatch)");
  Directory d;
  d.channels = std::max<uint32_t>(1, get<uint32_t>(in + 12));
  for (uint32_t l = 0; l < level_count; ++l) d.levels.push_back(decode_level(in + 16 + size_t(kLevelRecordBytes) * l));
  d.metadata_offset = get<uint64_t>(in + tail);
  d.metadata_bytes = get<uint64_t>(in + tail + 8);
  return d;
}

Level expected_level_shape(const Header& h, uint32_t level) {
  Level lv;
  lv.dims = h.dims;
  for (uint32_t l = 0; l < level; ++l) lv.dims = next_level_dims(lv.dims);
  for (int a = 0; a < 3; ++a) {
    lv.bricks[a] = checked::ceil_div(lv.dims[a], h.brick[a]);
    lv.blocks[a] = std::max<uint32_t>(1, lv.dims[a] / h.block_size);
  }
  return lv;
}

void check_level(const Level& lv, const Header& h, uint32_t level, uint64_t file_bytes, const std::string& path) {
  const std::string where = "'" + path + "' level " + std::to_string(level);
  const Level want = expected_level_shape(h, level);
  if (lv.dims != want.dims || lv.bricks != want.bricks || lv.blocks != want.blocks)
    throw Error(where + " has inconsistent dimensions");
  // Only an in-place index has external levels; a bit no reader knows changes what the level means.
  if ((lv.flags & ~kKnownLevelFlags) || (lv.external() && !h.external))
    throw Error(where + " has unknown or inconsistent level flags (" + std::to_string(lv.flags) + ")");
  // Bricks per axis are at most 2^28 (dims < 2^32, bricks >= 16 voxels), so the count can pass
  // 2^64 only through the product: checked, and bounded by what the file can index.
  const uint64_t bricks = checked::mul(checked::mul(lv.bricks[0], lv.bricks[1], where + " brick count"), lv.bricks[2],
                                       where + " brick count");
  const uint64_t brick_index =
      checked::mul(checked::mul(bricks, h.channels, where + " brick count"), kBrickEntryBytes, where + " brick index");
  const uint64_t summary_index = checked::mul(uint64_t(lv.blocks[2]) * h.channels, kSummaryEntryBytes,
                                              where + " summary index");
  if (!checked::within(lv.brick_index_offset, brick_index, file_bytes) ||
      !checked::within(lv.summary_index_offset, summary_index, file_bytes))
    throw Error("'" + path + "' is truncated (level " + std::to_string(level) + " index beyond the end)");
}

void check_brick_entry(const BrickEntry& e, uint64_t voxel_bytes, uint64_t file_bytes, const std::string& path,
                       const std::string& what, bool external) {
  if (external) {  // no payload in the file: the chunk's size and the voxels' CRC are checked when read
    if (!(e.min <= e.max)) throw Error("'" + path + "': " + what + " is corrupt (min > max or NaN)");
    return;
  }
  if (e.bytes != 0 && !checked::within(e.offset, e.bytes, file_bytes))
    throw Error("'" + path + "' is truncated (" + what + " beyond the end)");
  if (e.bytes > ZSTD_compressBound(voxel_bytes))
    throw Error("'" + path + "': " + what + " is corrupt (stored size " + std::to_string(e.bytes) +
                " exceeds the largest zstd frame for its " + std::to_string(voxel_bytes) + " bytes)");
  if (!(e.min <= e.max)) throw Error("'" + path + "': " + what + " is corrupt (min > max or NaN)");
}

void check_summary_entry(const SummaryEntry& e, uint64_t chunk_bytes, uint64_t file_bytes, const std::string& path,
                         const std::string& what) {
  if (!checked::within(e.offset, e.bytes, file_bytes))
    throw Error("'" + path + "' is truncated (" + what + " beyond the end)");
  if (e.bytes > ZSTD_compressBound(chunk_bytes))
    throw Error("'" + path + "': " + what + " is corrupt (stored size exceeds the largest zstd frame)");
}

uint64_t summary_chunk_bytes(const Level& lv, VoxelType type) {
  // For a level that check_level passed (or the converter made): blocks per axis <= dims, so the
  // product is at most 2 x the volume's bytes, and those are at most 2^62 (decode_header): no wrap.
  return uint64_t(lv.blocks[0]) * lv.blocks[1] * 2 * voxel_size(type);
}

std::string summary_chunk_name(uint32_t level, uint32_t layer) {
  return "block summaries of layer " + std::to_string(layer) + " of level " + std::to_string(level);
}

template <typename T>
void encode_summary_pairs(const T* pairs, size_t n, uint8_t* out) {
  // The values back to back, each put<T> (a memcpy on the little-endian host): one copy.
  std::memcpy(out, pairs, 2 * n * sizeof(T));
}

template <typename T>
void decode_summary_pairs(const uint8_t* in, size_t n, T* pairs, const std::string& path, uint32_t level,
                          uint32_t layer) {
  // The values back to back, each get<T> (a memcpy on the little-endian host): one copy, then
  // one pass that only compares (one test after the loop, so that it vectorises).
  // The test is written as an OR of "not ordered" into an unsigned so that -O3 (CMakeLists.txt)
  // vectorises it; a bool AND stayed a scalar loop of one pair per step, 65 ms of CPU in the
  // pig-heart's plan (docs/benchmarks.md, issue 31 item 5).
  std::memcpy(pairs, in, 2 * n * sizeof(T));
  unsigned disordered = 0;
  for (size_t i = 0; i < n; ++i) disordered |= unsigned(!(pairs[2 * i] <= pairs[2 * i + 1]));  // a NaN too
  if (disordered != 0)
    throw Error("'" + path + "': " + summary_chunk_name(level, layer) + " are corrupt (min > max or NaN)");
}

// The four value types of a .scv file (visit_voxel_type).
#define SCV_SUMMARY_PAIRS(T)                                                                     \
  template void encode_summary_pairs<T>(const T*, size_t, uint8_t*);                           \
  template void decode_summary_pairs<T>(const uint8_t*, size_t, T*, const std::string&, uint32_t, uint32_t);
SCV_SUMMARY_PAIRS(uint8_t)
SCV_SUMMARY_PAIRS(uint16_t)
SCV_SUMMARY_PAIRS(int16_t)
SCV_SUMMARY_PAIRS(float)
#undef SCV_SUMMARY_PAIRS

nlohmann::json encode_channels(const std::vector<ChannelDisplay>& channels) {
  nlohmann::json out = nlohmann::json::array();
  for (const ChannelDisplay& c : channels) {
    nlohmann::json e = {{"name", c.name}};
    if (c.color) e["color"] = {c.color->x, c.color->y, c.color->z};
    if (c.window) e["window"] = {c.window->first, c.window->second};
    e["visible"] = c.visible;
    out.push_back(std::move(e));
  }
  return out;
}

std::vector<ChannelDisplay> decode_channels(const nlohmann::json& metadata, uint32_t count, const std::string& path) {
  std::vector<ChannelDisplay> out(count);
  if (!metadata.is_object() || !metadata.contains("channels")) return out;
  const nlohmann::json& list = metadata["channels"];
  const std::string where = "'" + path + "': the metadata's \"channels\"";
  if (!list.is_array() || list.size() != count)
    throw Error(where + " is not a list of " + std::to_string(count) + " entr" + (count == 1 ? "y" : "ies") +
                " (the file has " + std::to_string(count) + " channel" + (count == 1 ? "" : "s") + ")");
  const auto finite = [](const nlohmann::json& v) { return v.is_number() && std::isfinite(v.get<double>()); };
  for (uint32_t c = 0; c < count; ++c) {
    const nlohmann::json& e = list[c];
    const std::string at = where + " entry " + std::to_string(c);
    if (!e.is_object()) throw Error(at + " is not an object");
    if (e.contains("name")) {
      if (!e["name"].is_string()) throw Error(at + ": \"name\" is not a string");
      out[c].name = e["name"].get<std::string>();
    }
    if (e.contains("color")) {
      const nlohmann::json& v = e["color"];
      // Each component finite and in [0, 1]: a renderer multiplies samples by it as is.
      const auto unit = [&](const nlohmann::json& x) { return finite(x) && x.get<double>() >= 0 && x.get<double>() <= 1; };
      if (!v.is_array() || v.size() != 3 || !unit(v[0]) || !unit(v[1]) || !unit(v[2]))
        throw Error(at + ": \"color\" is not [r, g, b] with each in 0..1");
      out[c].color = Vec3{v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
    }
    if (e.contains("window")) {
      const nlohmann::json& v = e["window"];
      // Finite and lo < hi: a renderer divides by hi - lo.
      if (!v.is_array() || v.size() != 2 || !finite(v[0]) || !finite(v[1]) || !(v[0].get<double>() < v[1].get<double>()))
        throw Error(at + ": \"window\" is not [lo, hi] with finite lo < hi");
      out[c].window = std::pair{v[0].get<double>(), v[1].get<double>()};
    }
    if (e.contains("visible")) {
      if (!e["visible"].is_boolean()) throw Error(at + ": \"visible\" is not true or false");
      out[c].visible = e["visible"].get<bool>();
    }
  }
  return out;
}

nlohmann::json encode_external(const External& e) {
  nlohmann::json levels = nlohmann::json::array();
  for (const ExternalLevel& l : e.levels)
    levels.push_back({{"level", l.level}, {"array", l.array}, {"metadata_crc", l.metadata_crc},
                      {"chunk_sizes", l.chunk_sizes}});
  return {{"format", "zarr"}, {"location", e.location}, {"levels", levels}};
}

External decode_external(const nlohmann::json& metadata, const std::string& path) {
  const std::string where = "'" + path + "': the metadata's \"external\"";
  if (!metadata.is_object() || !metadata.contains("external") || !metadata["external"].is_object())
    throw Error(where + " is missing (an in-place index names its Zarr store there)");
  const nlohmann::json& x = metadata["external"];
  const auto str = [&](const nlohmann::json& o, const char* key) {
    if (!o.contains(key) || !o[key].is_string()) throw Error(where + ": \"" + key + "\" is not a string");
    return o[key].get<std::string>();
  };
  if (str(x, "format") != "zarr") throw Error(where + ": only \"format\": \"zarr\" is known");
  External e;
  e.location = str(x, "location");
  if (!x.contains("levels") || !x["levels"].is_array()) throw Error(where + ": \"levels\" is not a list");
  for (const nlohmann::json& l : x["levels"]) {
    if (!l.is_object() || !l.contains("level") || !l["level"].is_number_unsigned())
      throw Error(where + ": a level entry has no \"level\" number");
    e.levels.push_back({l["level"].get<uint32_t>(), str(l, "array"), str(l, "metadata_crc"), str(l, "chunk_sizes")});
  }
  return e;
}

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
