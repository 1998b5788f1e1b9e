#include "io/scv_reader.hpp"

#include "maps/block_grid.hpp"
#include <tbb/parallel_for.h>
#include "shared_types.h"

#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <type_traits>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"
#include "io/zarr_bricks.hpp"

namespace sparsecast {
namespace {

std::array<uint32_t, 3> brick_coords(const scv::Level& lv, size_t i) {
  return {uint32_t(i % lv.bricks[0]), uint32_t(i / lv.bricks[0] % lv.bricks[1]),
          uint32_t(i / (size_t(lv.bricks[0]) * lv.bricks[1]))};
}

// "brick (x, y, z) of level l", and "of channel c" in a file of several.
std::string brick_name(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz, uint32_t channel, uint32_t channels) {
  return "brick (" + std::to_string(bx) + ", " + std::to_string(by) + ", " + std::to_string(bz) + ") of level " +
         std::to_string(level) + (channels > 1 ? " of channel " + std::to_string(channel) : "");
}

std::string chunk_name(uint32_t level, uint32_t layer, uint32_t channel, uint32_t channels) {
  return scv::summary_chunk_name(level, layer) + (channels > 1 ? " of channel " + std::to_string(channel) : "");
}

}  // namespace

bool ScvReader::is_scv(const std::string& path) {
  // Only a regular file is opened: a FIFO's open would block before the readers can refuse it.
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  uint8_t magic[8] = {};
  const bool ok = std::fread(magic, 1, 8, f) == 8 && std::memcmp(magic, scv::kMagic, 8) == 0;
  std::fclose(f);
  return ok;
}

ScvReader::ScvReader(const std::string& path, uint64_t eager_entries) : path_(path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw Error("input '" + path + "' does not exist or is not a file");
  file_bytes_ = std::filesystem::file_size(path, ec);
  file_ = std::fopen(path.c_str(), "rb");
  if (!file_) throw Error("cannot open '" + path + "': " + std::strerror(errno));
  try {
    if (file_bytes_ < scv::kHeaderBytes) throw Error("'" + path + "' is too short to be a brick file");
    uint8_t head[scv::kHeaderBytes];
    read_at(0, head, sizeof head);
    header_ = scv::decode_header(head, path);
    const uint32_t L = header_.level_count;
    const size_t dir_bytes = scv::directory_bytes(L);
    if (header_.directory_offset < scv::kHeaderBytes || !checked::within(header_.directory_offset, dir_bytes, file_bytes_))
      throw Error("'" + path + "' is truncated (directory beyond the end of the file)");
    std::vector<uint8_t> dir(dir_bytes);
    read_at(header_.directory_offset, dir.data(), dir.size());
    scv::Directory directory = scv::decode_directory(dir.data(), L, path);
    const uint32_t C = header_.channels;
    if (directory.channels != C)
      throw Error("'" + path + "' has a corrupt header or directory (channel counts " + std::to_string(C) + " and " +
                  std::to_string(directory.channels) + " differ)");
    bricks_.resize(size_t(L) * C);
    bricks_loaded_ = std::make_unique<std::once_flag[]>(size_t(L) * C);
    uint64_t entries = 0;
    for (uint32_t l = 0; l < L; ++l) {
      const scv::Level& lv = directory.levels[l];
      scv::check_level(lv, header_, l, file_bytes_, path);  // the indexes of all C channels in the file
      entries += lv.brick_count() * C;  // check_level: each level's index lies in the file, so no wrap
      const size_t summary_bytes = size_t(lv.blocks[2]) * scv::kSummaryEntryBytes;
      std::vector<uint8_t> raw(summary_bytes);
      const uint64_t chunk_bytes = scv::summary_chunk_bytes(lv, header_.type);
      for (uint32_t c = 0; c < C; ++c) {
        read_at(lv.summary_index_offset + c * summary_bytes, raw.data(), raw.size());
        std::vector<scv::SummaryEntry> sums(lv.blocks[2]);
        for (size_t i = 0; i < sums.size(); ++i) {
          sums[i] = scv::decode_summary_entry(&raw[i * scv::kSummaryEntryBytes]);
          scv::check_summary_entry(sums[i], chunk_bytes, file_bytes_, path, chunk_name(l, uint32_t(i), c, C));
        }
        summaries_.push_back(std::move(sums));
      }
      levels_.push_back(lv);
    }
    if (!checked::within(directory.metadata_offset, directory.metadata_bytes, file_bytes_) ||
        directory.metadata_bytes > scv::kMaxMetadataBytes)
      throw Error("'" + path + "' has corrupt metadata");
    metadata_.resize(directory.metadata_bytes);
    read_at(directory.metadata_offset, metadata_.data(), directory.metadata_bytes);
    // Metadata that is not JSON stays readable as a volume (`info` warns about it); "channels" in
    // metadata that is must be right.
    nlohmann::json meta;
    try {
      meta = parse_json(metadata_, "the metadata of '" + path + "'");
    } catch (const Error&) {
      meta = nullptr;
    }
    channels_ = scv::decode_channels(meta, C, path);
    if (entries <= eager_entries)
      for (uint32_t l = 0; l < L; ++l)
        for (uint32_t c = 0; c < C; ++c) bricks(l, c);
    if (header_.external) {
      if (C != 1) throw Error("'" + path + "': an in-place index holds one channel");
      external_ = std::make_shared<const ExternalBricks>(scv::decode_external(meta, path), header_, levels_, path);
    }
  } catch (...) {
    std::fclose(file_);
    file_ = nullptr;
    throw;
  }
}

ScvReader::~ScvReader() {
  if (file_) std::fclose(file_);
}

const std::vector<scv::BrickEntry>& ScvReader::bricks(uint32_t level, uint32_t channel) const {
  if (level >= levels_.size()) throw Error("internal error: level " + std::to_string(level) + " out of range");
  const uint32_t c = check_channel(channel);
  const size_t i = size_t(level) * header_.channels + c;
  // An exception leaves the flag unset (std::call_once): the next call tries again and throws again.
  std::call_once(bricks_loaded_[i], [&] { load_bricks(level, c); });
  return bricks_[i];
}

void ScvReader::load_bricks(uint32_t l, uint32_t c) const {
  const scv::Level& lv = levels_[l];
  const uint32_t C = header_.channels;
  // Channel c's entries follow channel c - 1's (formats/scv.md); check_level at open saw all C in the file.
  const size_t per_channel = lv.brick_count() * scv::kBrickEntryBytes;
  std::vector<uint8_t> raw(per_channel);
  read_at(lv.brick_index_offset + c * per_channel, raw.data(), raw.size());
  std::vector<scv::BrickEntry> entries(lv.brick_count());
  for (size_t i = 0; i < entries.size(); ++i) {
    entries[i] = scv::decode_brick_entry(&raw[i * scv::kBrickEntryBytes]);
    const auto [bx, by, bz] = brick_coords(lv, i);
    scv::check_brick_entry(entries[i], brick_voxel_bytes(lv, bx, by, bz), file_bytes_, path_,
                           brick_name(l, bx, by, bz, c, C), lv.external());
  }
  bricks_[size_t(l) * C + c] = std::move(entries);
}

const std::string& ScvReader::external_location() const {
  static const std::string none;
  return external_ ? external_->location() : none;
}

uint32_t ScvReader::check_channel(uint32_t channel) const {
  if (channel >= header_.channels)
    throw Error("'" + path_ + "' has no channel " + std::to_string(channel) + " (it has " +
                std::to_string(header_.channels) + " channel" + (header_.channels == 1 ? "" : "s") + ", 0.." +
                std::to_string(header_.channels - 1) + ")");
  return channel;
}

std::pair<double, double> ScvReader::channel_range(uint32_t c) const {
  check_channel(c);
  if (header_.channels == 1) return {header_.value_min, header_.value_max};
  double lo = INFINITY, hi = -INFINITY;
  for (const scv::BrickEntry& e : bricks(0, c)) {
    if (std::isfinite(e.min)) lo = std::min(lo, e.min);
    if (std::isfinite(e.max)) hi = std::max(hi, e.max);
  }
  if (!(lo <= hi)) return {0.0, 0.0};
  return {lo, hi};
}

uint64_t ScvReader::brick_voxel_bytes(const scv::Level& lv, uint32_t bx, uint32_t by, uint32_t bz) const {
  // bx < bricks = ceil(dims / S), so bx * S < dims: the subtraction cannot wrap (nor the product:
  // both are below dims < 2^32).
  const Dims& S = header_.brick;
  const uint64_t w = std::min(S[0], lv.dims[0] - bx * S[0]), h = std::min(S[1], lv.dims[1] - by * S[1]),
                 d = std::min(S[2], lv.dims[2] - bz * S[2]);
  return w * h * d * voxel_size(header_.type);
}

void ScvReader::read_at(uint64_t offset, void* dst, size_t bytes) const {
  if (bytes == 0) return;
  // pread: safe to call from several threads at once.
  size_t done = 0;
  while (done < bytes) {
    const ssize_t n = ::pread(fileno(file_), static_cast<uint8_t*>(dst) + done, bytes - done, off_t(offset + done));
    if (n <= 0) throw Error("'" + path_ + "' is truncated or unreadable at byte " + std::to_string(offset + done));
    done += size_t(n);
  }
}

std::vector<uint8_t> ScvReader::decompress(uint64_t offset, uint32_t bytes, size_t expected, uint32_t crc,
                                           const std::string& what) const {
  std::vector<uint8_t> packed, out;
  decompress_into(offset, bytes, expected, crc, what, packed, out);
  return out;
}

void ScvReader::decompress_into(uint64_t offset, uint32_t bytes, size_t expected, uint32_t crc, const std::string& what,
                                std::vector<uint8_t>& packed, std::vector<uint8_t>& out) const {
  packed.resize(bytes);
  try {
    read_at(offset, packed.data(), bytes);
  } catch (const Error&) {
    throw Error("'" + path_ + "': " + what + " cannot be read (file truncated or unreadable at byte " +
                std::to_string(offset) + ")");
  }
  // The CRC covers the stored bytes: checked before zstd sees them, at 1/ratio of the cost.
  if (scv::crc32(packed.data(), packed.size()) != crc)
    throw Error("'" + path_ + "': " + what + " is corrupt (checksum mismatch)");
  out.resize(expected);
  const size_t n = ZSTD_decompress(out.data(), out.size(), packed.data(), packed.size());
  if (ZSTD_isError(n) || n != expected)
    throw Error("'" + path_ + "': " + what + " is corrupt (decompression failed)");
}

std::vector<uint8_t> ScvReader::read_brick(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz,
                                           uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  const size_t vs = voxel_size(header_.type);
  if (bx >= lv.bricks[0] || by >= lv.bricks[1] || bz >= lv.bricks[2])
    throw Error("internal error: brick outside the level");
  const scv::BrickEntry& e = bricks(level, channel)[(size_t(bz) * lv.bricks[1] + by) * lv.bricks[0] + bx];
  const size_t expected = brick_voxel_bytes(lv, bx, by, bz);
  const std::string what = brick_name(level, bx, by, bz, channel, header_.channels);
  if (e.bytes == 0) {  // empty brick: every voxel equals min
    // A forged min outside the type's range would make the conversion below undefined.
    const auto [lo, hi] = voxel_type_limits(header_.type);
    if (!(e.min >= lo && e.min <= hi)) throw Error("'" + path_ + "': " + what + " is corrupt (value out of range)");
    std::vector<uint8_t> out(expected);
    std::vector<uint8_t> one(vs);
    switch (header_.type) {
      case VoxelType::UInt8: one[0] = uint8_t(e.min); break;
      case VoxelType::UInt16: { const uint16_t v = uint16_t(e.min); std::memcpy(one.data(), &v, 2); break; }
      case VoxelType::Int16: { const int16_t v = int16_t(e.min); std::memcpy(one.data(), &v, 2); break; }
      case VoxelType::Float32: { const float v = float(e.min); std::memcpy(one.data(), &v, 4); break; }
    }
    for (size_t i = 0; i < expected; i += vs) std::memcpy(&out[i], one.data(), vs);
    if (scv::crc32(out.data(), out.size()) != e.crc) throw Error("'" + path_ + "': " + what + " is corrupt (checksum mismatch)");
    return out;
  }
  if (lv.external()) return external_->read_brick(level, bx, by, bz, e, expected);
  return decompress(e.offset, e.bytes, expected, e.crc, what);
}

uint64_t ScvReader::brick_group(uint32_t level, uint32_t brick) const {
  const scv::Level& lv = levels_.at(level);
  if (!lv.external()) return brick;
  const uint32_t nx = lv.bricks[0], ny = lv.bricks[1];
  // A group number above any brick index (< 2^32) of an internal level: chunk numbers of external levels are
  // below 2^56, so with the high bit set they never equal a brick index.
  return external_->chunk_of({level, brick % nx, brick / nx % ny, brick / nx / ny}) | uint64_t(1) << 63;
}

void ScvReader::prefetch_bricks(const std::vector<std::pair<uint32_t, uint32_t>>& bricks) const {
  if (!external_) return;
  std::vector<ExternalBricks::BrickAt> list;
  list.reserve(bricks.size());
  for (const auto& [level, brick] : bricks) {
    if (level >= levels_.size() || !levels_[level].external()) continue;
    const scv::Level& lv = levels_[level];
    if (brick >= bricks_[size_t(level) * header_.channels].size()) continue;
    if (bricks_[size_t(level) * header_.channels][brick].bytes == 0) continue;  // empty: no chunk read
    const uint32_t nx = lv.bricks[0], ny = lv.bricks[1];
    list.push_back({level, brick % nx, brick / nx % ny, brick / nx / ny});
  }
  external_->prefetch(list);
}

void ScvReader::set_chunk_cache_bytes(uint64_t bytes) const {
  if (external_) external_->set_cache_bytes(bytes);
}

std::vector<uint8_t> ScvReader::read_brick_slab(uint32_t level, uint32_t bz, uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  check_channel(channel);
  const Dims& S = header_.brick;
  const size_t vs = voxel_size(header_.type);
  const uint32_t depth = std::min(S[2], lv.dims[2] - bz * S[2]);
  std::vector<uint8_t> slab(size_t(lv.dims[0]) * lv.dims[1] * depth * vs);
  for (uint32_t by = 0; by < lv.bricks[1]; ++by)
    for (uint32_t bx = 0; bx < lv.bricks[0]; ++bx) {
      const auto brick = read_brick(level, bx, by, bz, channel);
      const uint32_t w = std::min(S[0], lv.dims[0] - bx * S[0]), h = std::min(S[1], lv.dims[1] - by * S[1]);
      for (uint32_t z = 0; z < depth; ++z)
        for (uint32_t y = 0; y < h; ++y)
          std::memcpy(&slab[((size_t(z) * lv.dims[1] + by * S[1] + y) * lv.dims[0] + bx * S[0]) * vs],
                      &brick[(size_t(z) * h + y) * w * vs], size_t(w) * vs);
    }
  return slab;
}

DenseVolume ScvReader::read_level(uint32_t level, uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  check_channel(channel);
  DenseVolume v;
  v.info.dims = lv.dims;
  v.info.type = header_.type;
  const double scale = double(1u << level);
  v.info.spacing = header_.spacing * scale;
  v.data.resize(v.info.byte_size());
  if (lv.external() && external_) {
    // An in-place index's external level (the default table's histogram of a remote store): its
    // bricks read chunk by chunk (each chunk's bricks one after the other, so each chunk is read
    // and decoded once however small the chunk cache), the chunks' reads all started ahead
    // (prefetch_bricks: the transport's pool of concurrent requests, not one round trip a brick).
    const Dims& S = header_.brick;
    const size_t vs = voxel_size(header_.type);
    const uint32_t count = lv.bricks[0] * lv.bricks[1] * lv.bricks[2];
    std::vector<uint32_t> order(count);
    for (uint32_t i = 0; i < count; ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(),
                     [&](uint32_t a, uint32_t b) { return brick_group(level, a) < brick_group(level, b); });
    std::vector<std::pair<uint32_t, uint32_t>> ahead;
    ahead.reserve(count);
    for (uint32_t i : order) ahead.emplace_back(level, i);
    prefetch_bricks(ahead);
    for (uint32_t i : order) {
      const uint32_t bx = i % lv.bricks[0], by = i / lv.bricks[0] % lv.bricks[1], bz = i / lv.bricks[0] / lv.bricks[1];
      const auto brick = read_brick(level, bx, by, bz, channel);
      // The brick's clipped shape, as read_brick_slab copies it.
      const uint32_t w = std::min(S[0], lv.dims[0] - bx * S[0]), h = std::min(S[1], lv.dims[1] - by * S[1]),
                     d = std::min(S[2], lv.dims[2] - bz * S[2]);
      for (uint32_t z = 0; z < d; ++z)
        for (uint32_t y = 0; y < h; ++y)
          std::memcpy(&v.data[((size_t(bz * S[2] + z) * lv.dims[1] + by * S[1] + y) * lv.dims[0] + bx * S[0]) * vs],
                      &brick[(size_t(z) * h + y) * w * vs], size_t(w) * vs);
    }
    prefetch_bricks({});
    return v;
  }
  size_t at = 0;
  for (uint32_t bz = 0; bz < lv.bricks[2]; ++bz) {
    const auto slab = read_brick_slab(level, bz, channel);
    std::memcpy(&v.data[at], slab.data(), slab.size());
    at += slab.size();
  }
  return v;
}

void ScvReader::for_each_summary_in_layer(uint32_t level, uint32_t z,
                                          const std::function<void(size_t, double, double)>& f,
                                          uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  const size_t layer = size_t(lv.blocks[0]) * lv.blocks[1];
  const auto& e = summaries(level, channel).at(z);
  const auto chunk = decompress(e.offset, e.bytes, scv::summary_chunk_bytes(lv, header_.type), e.crc,
                                chunk_name(level, z, channel, header_.channels));
  scv::visit_voxel_type(header_.type, [&](auto tag) {
    using T = decltype(tag);
    std::vector<T> pairs(2 * size_t(lv.blocks[0]));
    for (uint32_t y = 0; y < lv.blocks[1]; ++y) {
      const size_t first = size_t(y) * lv.blocks[0];
      scv::decode_summary_pairs(&chunk[first * 2 * sizeof(T)], lv.blocks[0], pairs.data(), path_, level, z);
      for (uint32_t x = 0; x < lv.blocks[0]; ++x) f(z * layer + first + x, double(pairs[2 * x]), double(pairs[2 * x + 1]));
    }
  });
}

void ScvReader::for_each_block_summary(uint32_t level, const std::function<void(size_t, double, double)>& f,
                                       uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  check_channel(channel);
  for (uint32_t z = 0; z < lv.blocks[2]; ++z) for_each_summary_in_layer(level, z, f, channel);
}

std::vector<std::pair<double, double>> ScvReader::read_block_summaries(uint32_t level, uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  check_channel(channel);
  std::vector<std::pair<double, double>> out(size_t(lv.blocks[0]) * lv.blocks[1] * lv.blocks[2]);
  for_each_block_summary(level, [&](size_t i, double lo, double hi) { out[i] = {lo, hi}; }, channel);
  return out;
}

// The file's own summaries of one channel, packed.
static std::vector<uint32_t> packed_summaries(const ScvReader& r, uint32_t level, const ValueMapping& mapping,
                                              uint32_t channel) {
  const scv::Level& lv = r.levels().at(level);
  std::vector<uint32_t> out(size_t(lv.blocks[0]) * lv.blocks[1] * lv.blocks[2]);
  r.for_each_block_summary(level, [&](size_t i, double lo, double hi) { out[i] = pack_block_range(lo, hi, mapping); },
                           channel);
  return out;
}

std::vector<uint32_t> ScvReader::read_block_ranges(uint32_t level, const ValueMapping& mapping) const {
  return packed_summaries(*this, level, mapping, 0);
}

std::vector<uint32_t> ScvReader::read_block_ranges(uint32_t level, const ValueMapping& mapping, unsigned block_size,
                                                 uint32_t channel) const {
  const scv::Level& lv = levels_.at(level);
  const uint32_t sb = header_.block_size;
  const auto& layers = summaries(level, channel);  // checks the channel
  if (block_size == sb) return packed_summaries(*this, level, mapping, channel);
  if (block_size < sb || block_size % sb)
    throw Error("internal error: blocks of " + std::to_string(block_size) + " cannot merge the file's summaries of " +
                std::to_string(sb));
  const BlockGrid grid = make_block_grid(lv.dims, block_size);
  // Summary block s starts at voxel s * sb and lies in target block min(s * sb / B, map - 1) (the
  // last block holds the remainder, as BlockGrid says). Merged packed: min of the low halves, max
  // of the high halves, from the neutral kBlockNotResident = (65535, 0); packing is monotone in
  // both ends (floor and ceil), so merging packed ranges equals packing merged ones, and the
  // result is what sparse_block_ranges made from the 4^3 summaries.
  std::vector<uint32_t> out(grid.block_count(), shader::kBlockNotResident);
  auto target = [&](uint32_t s, int a) { return std::min<uint32_t>(s * sb / block_size, grid.map[a] - 1); };
  std::vector<uint32_t> tx(lv.blocks[0]), ty(lv.blocks[1]);
  for (uint32_t s = 0; s < lv.blocks[0]; ++s) tx[s] = target(s, 0);
  for (uint32_t s = 0; s < lv.blocks[1]; ++s) ty[s] = target(s, 1);
  const uint64_t chunk_bytes = scv::summary_chunk_bytes(lv, header_.type);
  // Integer samples pack through a table per stored value (the same pack_block_range, computed
  // once per value: 171 M summaries at 2048 x 2048 x 2612 otherwise cost a floor and a ceil each).
  std::vector<uint16_t> qlo, qhi;
  if (header_.type != VoxelType::Float32) {
    const size_t n = header_.type == VoxelType::UInt8 ? 256 : 65536;
    qlo.resize(n), qhi.resize(n);
    for (size_t v = 0; v < n; ++v) {
      const double x = header_.type == VoxelType::Int16 ? double(int16_t(uint16_t(v))) : double(v);
      const uint32_t r = pack_block_range(x, x, mapping);
      qlo[v] = uint16_t(r & 0xffffu), qhi[v] = uint16_t(r >> 16);
    }
  }
  // One row of summaries (decoded pairs) merged into one row of target blocks.
  auto merge_row = [&](const auto* pairs, uint32_t* row) {
    using T = std::remove_cv_t<std::remove_pointer_t<decltype(pairs)>>;
    const uint32_t n = lv.blocks[0];
    for (uint32_t sx = 0; sx < n; ++sx) {
      uint32_t r;
      if constexpr (std::is_same_v<T, float>)
        r = pack_block_range(pairs[2 * sx], pairs[2 * sx + 1], mapping);
      else if constexpr (std::is_same_v<T, int16_t>)  // the tables are indexed by the stored bits
        r = uint32_t(qlo[uint16_t(pairs[2 * sx])]) | uint32_t(qhi[uint16_t(pairs[2 * sx + 1])]) << 16;
      else
        r = uint32_t(qlo[pairs[2 * sx]]) | uint32_t(qhi[pairs[2 * sx + 1]]) << 16;
      uint32_t& m = row[tx[sx]];
      m = std::min(m & 0xffffu, r & 0xffffu) | (std::max(m >> 16, r >> 16) << 16);
    }
  };
  // One task per target layer: it alone writes that layer, from the summary layers inside it.
  // The buffers are reused per thread: a fresh 2 MiB allocation per layer is fresh memory that
  // faults in page by page. The type is decided once per call.
  scv::visit_voxel_type(header_.type, [&](auto tag) {
    using T = decltype(tag);
    tbb::parallel_for(uint32_t(0), grid.map[2], [&](uint32_t tz) {
      thread_local std::vector<uint8_t> packed, chunk;
      thread_local std::vector<T> pairs;
      pairs.resize(2 * size_t(lv.blocks[0]));
      const uint32_t z0 = tz * block_size / sb, z1 = tz + 1 == grid.map[2] ? lv.blocks[2] : (tz + 1) * block_size / sb;
      uint32_t* dst = out.data() + size_t(tz) * grid.map[1] * grid.map[0];
      for (uint32_t z = z0; z < z1; ++z) {
        const auto& e = layers.at(z);
        decompress_into(e.offset, e.bytes, chunk_bytes, e.crc, chunk_name(level, z, channel, header_.channels), packed,
                        chunk);
        for (uint32_t sy = 0; sy < lv.blocks[1]; ++sy) {
          scv::decode_summary_pairs(chunk.data() + size_t(sy) * lv.blocks[0] * 2 * sizeof(T), lv.blocks[0],
                                    pairs.data(), path_, level, z);
          merge_row(pairs.data(), dst + size_t(ty[sy]) * grid.map[0]);
        }
      }
    });
  });
  return out;
}

}  // namespace sparsecast
