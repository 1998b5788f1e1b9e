#include "io/scv_reader.hpp"

#include "core/block_grid.hpp"

#include <unistd.h>
#include <zstd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "core/error.hpp"

namespace sparsecast {

bool ScvReader::is_scv(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  uint8_t magic[8] = {};
  const bool ok = std::fread(magic, 1, 8, f) == 8 && std::memcmp(magic, scv::kMagic, 8) == 0;
  std::fclose(f);
  return ok;
}

ScvReader::ScvReader(const std::string& path) : path_(path) {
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
    const size_t dir_bytes = 16 + size_t(scv::kLevelRecordBytes) * L + 20;
    if (header_.directory_offset < scv::kHeaderBytes || header_.directory_offset + dir_bytes > file_bytes_)
      throw Error("'" + path + "' is truncated (directory beyond the end of the file)");
    std::vector<uint8_t> dir(dir_bytes);
    read_at(header_.directory_offset, dir.data(), dir.size());
    if (std::memcmp(dir.data(), scv::kDirectoryMagic, 8) != 0 || scv::get<uint32_t>(&dir[8]) != L)
      throw Error("'" + path + "' has a corrupt directory");
    const size_t tail = 16 + size_t(scv::kLevelRecordBytes) * L;
    if (scv::get<uint32_t>(&dir[tail + 16]) != scv::crc32(dir.data(), tail + 16))
      throw Error("'" + path + "' has a corrupt directory (CRC mismatch)");
    Dims expected = header_.dims;
    for (uint32_t l = 0; l < L; ++l, expected = scv::next_level_dims(expected)) {
      const uint8_t* p = &dir[16 + scv::kLevelRecordBytes * l];
      scv::Level lv;
      for (int a = 0; a < 3; ++a) {
        lv.dims[a] = scv::get<uint32_t>(p + 4 * a);
        lv.bricks[a] = scv::get<uint32_t>(p + 12 + 4 * a);
        lv.blocks[a] = scv::get<uint32_t>(p + 24 + 4 * a);
        if (lv.dims[a] != expected[a] || lv.bricks[a] != (expected[a] + header_.brick[a] - 1) / header_.brick[a] ||
            lv.blocks[a] != std::max<uint32_t>(1, expected[a] / header_.block_size))
          throw Error("'" + path + "' level " + std::to_string(l) + " has inconsistent dimensions");
      }
      lv.brick_index_offset = scv::get<uint64_t>(p + 40);
      lv.summary_index_offset = scv::get<uint64_t>(p + 48);
      lv.raw_bytes = scv::get<uint64_t>(p + 56);
      lv.compressed_bytes = scv::get<uint64_t>(p + 64);
      const uint64_t brick_index_bytes = uint64_t(lv.brick_count()) * scv::kBrickEntryBytes;
      const uint64_t summary_index_bytes = uint64_t(lv.blocks[2]) * scv::kSummaryEntryBytes;
      if (lv.brick_index_offset + brick_index_bytes > file_bytes_ ||
          lv.summary_index_offset + summary_index_bytes > file_bytes_)
        throw Error("'" + path + "' is truncated (level " + std::to_string(l) + " index beyond the end)");
      std::vector<uint8_t> raw(brick_index_bytes);
      read_at(lv.brick_index_offset, raw.data(), raw.size());
      std::vector<scv::BrickEntry> entries(lv.brick_count());
      for (size_t i = 0; i < entries.size(); ++i) {
        const uint8_t* e = &raw[i * scv::kBrickEntryBytes];
        entries[i] = {scv::get<uint64_t>(e), scv::get<uint32_t>(e + 8), scv::get<uint32_t>(e + 12),
                      scv::get<double>(e + 16), scv::get<double>(e + 24)};
        if (entries[i].offset + entries[i].bytes > file_bytes_)
          throw Error("'" + path + "' is truncated (brick " + std::to_string(i) + " of level " +
                      std::to_string(l) + " beyond the end)");
      }
      raw.resize(summary_index_bytes);
      read_at(lv.summary_index_offset, raw.data(), raw.size());
      std::vector<scv::SummaryEntry> sums(lv.blocks[2]);
      for (size_t i = 0; i < sums.size(); ++i) {
        const uint8_t* e = &raw[i * scv::kSummaryEntryBytes];
        sums[i] = {scv::get<uint64_t>(e), scv::get<uint32_t>(e + 8), scv::get<uint32_t>(e + 12)};
        if (sums[i].offset + sums[i].bytes > file_bytes_)
          throw Error("'" + path + "' is truncated (block summaries of level " + std::to_string(l) + ")");
      }
      levels_.push_back(lv);
      bricks_.push_back(std::move(entries));
      summaries_.push_back(std::move(sums));
    }
    const uint64_t meta_offset = scv::get<uint64_t>(&dir[tail]);
    const uint64_t meta_bytes = scv::get<uint64_t>(&dir[tail + 8]);
    if (meta_offset + meta_bytes > file_bytes_ || meta_bytes > (16u << 20))
      throw Error("'" + path + "' has corrupt metadata");
    metadata_.resize(meta_bytes);
    read_at(meta_offset, metadata_.data(), meta_bytes);
  } catch (...) {
    std::fclose(file_);
    file_ = nullptr;
    throw;
  }
}

ScvReader::~ScvReader() {
  if (file_) std::fclose(file_);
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
  std::vector<uint8_t> packed(bytes);
  read_at(offset, packed.data(), bytes);
  // The CRC covers the stored bytes: checked before zstd sees them, at 1/ratio of the cost.
  if (scv::crc32(packed.data(), packed.size()) != crc)
    throw Error("'" + path_ + "': " + what + " is corrupt (checksum mismatch)");
  std::vector<uint8_t> out(expected);
  const size_t n = ZSTD_decompress(out.data(), out.size(), packed.data(), packed.size());
  if (ZSTD_isError(n) || n != expected)
    throw Error("'" + path_ + "': " + what + " is corrupt (decompression failed)");
  return out;
}

std::vector<uint8_t> ScvReader::read_brick(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz) const {
  const scv::Level& lv = levels_.at(level);
  const Dims& S = header_.brick;
  const size_t vs = voxel_size(header_.type);
  const size_t w = std::min(S[0], lv.dims[0] - bx * S[0]), h = std::min(S[1], lv.dims[1] - by * S[1]),
               d = std::min(S[2], lv.dims[2] - bz * S[2]);
  const scv::BrickEntry& e = bricks_[level][(size_t(bz) * lv.bricks[1] + by) * lv.bricks[0] + bx];
  const size_t expected = w * h * d * vs;
  const std::string what = "brick (" + std::to_string(bx) + ", " + std::to_string(by) + ", " +
                           std::to_string(bz) + ") of level " + std::to_string(level);
  if (e.bytes == 0) {  // empty brick: every voxel equals min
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
  return decompress(e.offset, e.bytes, expected, e.crc, what);
}

std::vector<uint8_t> ScvReader::read_brick_slab(uint32_t level, uint32_t bz) const {
  const scv::Level& lv = levels_.at(level);
  const Dims& S = header_.brick;
  const size_t vs = voxel_size(header_.type);
  const uint32_t depth = std::min(S[2], lv.dims[2] - bz * S[2]);
  std::vector<uint8_t> slab(size_t(lv.dims[0]) * lv.dims[1] * depth * vs);
  for (uint32_t by = 0; by < lv.bricks[1]; ++by)
    for (uint32_t bx = 0; bx < lv.bricks[0]; ++bx) {
      const auto brick = read_brick(level, bx, by, bz);
      const uint32_t w = std::min(S[0], lv.dims[0] - bx * S[0]), h = std::min(S[1], lv.dims[1] - by * S[1]);
      for (uint32_t z = 0; z < depth; ++z)
        for (uint32_t y = 0; y < h; ++y)
          std::memcpy(&slab[((size_t(z) * lv.dims[1] + by * S[1] + y) * lv.dims[0] + bx * S[0]) * vs],
                      &brick[(size_t(z) * h + y) * w * vs], size_t(w) * vs);
    }
  return slab;
}

DenseVolume ScvReader::read_level(uint32_t level) const {
  const scv::Level& lv = levels_.at(level);
  DenseVolume v;
  v.info.dims = lv.dims;
  v.info.type = header_.type;
  const double scale = double(1u << level);
  v.info.spacing = header_.spacing * scale;
  v.data.resize(v.info.byte_size());
  size_t at = 0;
  for (uint32_t bz = 0; bz < lv.bricks[2]; ++bz) {
    const auto slab = read_brick_slab(level, bz);
    std::memcpy(&v.data[at], slab.data(), slab.size());
    at += slab.size();
  }
  return v;
}

void ScvReader::for_each_block_summary(uint32_t level, const std::function<void(size_t, double, double)>& f) const {
  const scv::Level& lv = levels_.at(level);
  const size_t vs = voxel_size(header_.type);
  const size_t layer = size_t(lv.blocks[0]) * lv.blocks[1];
  for (uint32_t z = 0; z < lv.blocks[2]; ++z) {
    const auto& e = summaries_[level][z];
    const auto chunk = decompress(e.offset, e.bytes, layer * 2 * vs, e.crc,
                                  "block summaries of layer " + std::to_string(z) + " of level " + std::to_string(level));
    for (size_t i = 0; i < layer; ++i) {
      double v[2];
      for (int k = 0; k < 2; ++k) {
        const uint8_t* p = &chunk[(2 * i + k) * vs];
        switch (header_.type) {
          case VoxelType::UInt8: v[k] = *p; break;
          case VoxelType::UInt16: v[k] = scv::get<uint16_t>(p); break;
          case VoxelType::Int16: v[k] = scv::get<int16_t>(p); break;
          case VoxelType::Float32: v[k] = scv::get<float>(p); break;
        }
      }
      f(z * layer + i, v[0], v[1]);
    }
  }
}

std::vector<std::pair<double, double>> ScvReader::read_block_summaries(uint32_t level) const {
  const scv::Level& lv = levels_.at(level);
  std::vector<std::pair<double, double>> out(size_t(lv.blocks[0]) * lv.blocks[1] * lv.blocks[2]);
  for_each_block_summary(level, [&](size_t i, double lo, double hi) { out[i] = {lo, hi}; });
  return out;
}

std::vector<uint32_t> ScvReader::read_block_ranges(uint32_t level, const ValueMapping& mapping) const {
  const scv::Level& lv = levels_.at(level);
  std::vector<uint32_t> out(size_t(lv.blocks[0]) * lv.blocks[1] * lv.blocks[2]);
  for_each_block_summary(level, [&](size_t i, double lo, double hi) { out[i] = pack_block_range(lo, hi, mapping); });
  return out;
}

}  // namespace sparsecast
