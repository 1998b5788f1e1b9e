#pragma once
// A brick file in memory whose records can be changed and re-encoded with valid CRCs, so that
// tests and the structure-aware fuzzer reach the semantic checks behind the checksums (a random
// flip is always caught by a CRC). Only the scv:: encoders and decoders are used.
#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include "io/scv_format.hpp"

namespace sparsecast::test_support {

struct ScvPatch {
  std::vector<uint8_t> bytes;
  scv::Header header;
  scv::Directory directory;

  static ScvPatch from_bytes(std::vector<uint8_t> b) {
    ScvPatch p;
    p.bytes = std::move(b);
    p.header = scv::decode_header(p.bytes.data(), "patch");
    p.directory = scv::decode_directory(&p.bytes[p.header.directory_offset], p.header.level_count, "patch");
    return p;
  }
  static ScvPatch load(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return from_bytes({std::istreambuf_iterator<char>(in), {}});
  }
  // Re-encodes the header and the directory (at the header's directory offset, growing the file
  // when the directory no longer fits; header.level_count follows the directory's levels).
  void write_header_and_directory() {
    const std::vector<uint8_t> dir = scv::encode_directory(directory);
    if (header.directory_offset + dir.size() > bytes.size()) bytes.resize(header.directory_offset + dir.size());
    std::copy(dir.begin(), dir.end(), bytes.begin() + std::ptrdiff_t(header.directory_offset));
    write_header();
  }
  // The header alone (its CRC recomputed), whatever it now says.
  void write_header() {
    uint8_t h[scv::kHeaderBytes];
    scv::encode_header(header, h);
    std::copy(h, h + scv::kHeaderBytes, bytes.begin());
  }
  scv::BrickEntry brick(uint32_t level, size_t i) const {
    return scv::decode_brick_entry(&bytes[directory.levels[level].brick_index_offset + i * scv::kBrickEntryBytes]);
  }
  void set_brick(uint32_t level, size_t i, const scv::BrickEntry& e) {
    scv::encode_brick_entry(e, &bytes[directory.levels[level].brick_index_offset + i * scv::kBrickEntryBytes]);
  }
  scv::SummaryEntry summary(uint32_t level, size_t i) const {
    return scv::decode_summary_entry(&bytes[directory.levels[level].summary_index_offset + i * scv::kSummaryEntryBytes]);
  }
  void set_summary(uint32_t level, size_t i, const scv::SummaryEntry& e) {
    scv::encode_summary_entry(e, &bytes[directory.levels[level].summary_index_offset + i * scv::kSummaryEntryBytes]);
  }
  // Appends `data` at the end of the file; returns its offset.
  uint64_t append(const std::string& data) {
    const uint64_t at = bytes.size();
    bytes.insert(bytes.end(), data.begin(), data.end());
    return at;
  }
  // Flips one byte in the payload of the last brick of `level` whose max is at least `min_max`
  // (a brick the transfer function needs): its CRC no longer matches. False if there is none.
  bool corrupt_brick_payload(uint32_t level, double min_max) {
    const scv::Level& lv = directory.levels[level];
    const size_t count = size_t(lv.bricks[0]) * lv.bricks[1] * lv.bricks[2];
    uint64_t at = 0;
    for (size_t i = 0; i < count; ++i) {
      const scv::BrickEntry e = brick(level, i);
      if (e.bytes > 0 && e.max >= min_max) at = e.offset + e.bytes / 2;
    }
    if (at == 0) return false;
    bytes[at] ^= 0x5a;
    return true;
  }
  void save(const std::string& path) const {
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  }
};

}  // namespace sparsecast::test_support
