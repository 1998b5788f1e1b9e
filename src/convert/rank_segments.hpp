#pragma once
// Where a rank's pieces of a distributed convert go in the one file (parallel_convert.cpp): its
// spool's segments (runs of pieces between two segment marks), placed by every rank's list in
// segment_key order, and the copy of each into the shared temporary file; the level entries
// that point into them, sent to rank 0 with their offsets in the file.
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "convert/convert_output.hpp"
#include "convert/level_builder.hpp"
#include "convert/scv_assembly.hpp"
#include "util/error.hpp"

namespace sparsecast::convert_detail {

// A rank's bytes of the output: from spool offset `spool`, `size` bytes, at `global` in the file.
struct Segment {
  uint64_t key = 0, spool = 0, size = 0, global = 0;
};

// The segments of everything `out` holds, in spool order (two marks of one key: one segment).
std::vector<Segment> segments_of(const Output& out);
// Every rank's segments in the file's order (one allgather of keys and sizes, then the exclusive
// scan in key order, from the header's end): sets `global` of this rank's. Returns the end of the
// last segment of all ranks. Collective.
uint64_t place(std::vector<Segment>& mine);
// The file offset of spool offset `offset` (inside one of the segments, sorted by spool).
uint64_t global_offset(const std::vector<Segment>& segs, uint64_t offset);

// Bytes of a message, written and read in order (the same binary on every rank).
struct Pack {
  std::vector<uint8_t> bytes;
  size_t at = 0;
  template <typename T>
  void put(const T& v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
  void put_bytes(const uint8_t* p, size_t n) { bytes.insert(bytes.end(), p, p + n); }
  template <typename T>
  T get() {
    T v;
    need(sizeof(T));
    std::memcpy(&v, bytes.data() + at, sizeof(T));
    at += sizeof(T);
    return v;
  }
  const uint8_t* get_bytes(size_t n) {
    need(n);
    at += n;
    return bytes.data() + at - n;
  }
  void need(size_t n) const {
    if (bytes.size() - at < n) throw Error("internal error: a short message between ranks");
  }
};

// A builder's part of one level, kept after the builder is gone (the channel's pieces are in the
// spool): its level record, value range and entries (offsets in the spool).
struct LevelPart {
  uint32_t channel = 0, level = 0;
  scv::Level record;
  Range range;
  uint64_t first_brick = 0, first_summary = 0;
  std::vector<scv::BrickEntry> bricks;
  std::vector<scv::SummaryEntry> summaries;
};

LevelPart part_of(uint32_t channel, uint32_t l, const LevelBuilder& b);
// A level part for rank 0, its entries' offsets moved from the spool to the file (segs placed).
void pack_level(Pack& p, const LevelPart& part, const std::vector<Segment>& segs, uint64_t& bricks_written);

// Rank 0: every rank's level parts into the channels' levels (record byte counts summed,
// entries placed), for encode_tail.
struct Assembly {
  std::vector<ChannelLevels> channels;
  std::vector<std::vector<uint8_t>> seen;     // per channel and level: a record arrived
  std::vector<std::vector<uint64_t>> filled;  // entries placed
  Assembly(uint32_t C, uint32_t L);
  void unpack(Pack& p);
  void check_complete() const;  // throws Error where an entry is missing
};

// The shared temporary file as this rank writes it: its own descriptor (open O_WRONLY on the
// file rank 0 made), positioned writes only, so that ranks on one machine or on a POSIX shared
// file system (Lustre, GPFS) write their disjoint ranges of it at once.
class RankFile {
 public:
  explicit RankFile(const std::string& path);
  ~RankFile();
  RankFile(const RankFile&) = delete;
  RankFile& operator=(const RankFile&) = delete;
  void write_at(uint64_t offset, const void* data, size_t bytes);  // throws Error (ENOSPC: says so)
  // Copies the segments from descriptor `spool` (named `spool_name` in errors) into the file, in
  // the kernel (copy_file_range: no copy through this process; a plain read and write where the
  // file systems do not support it).
  void copy_segments(int spool, const std::string& spool_name, const std::vector<Segment>& segs);
  void close();  // throws Error

 private:
  std::string path_;
  int fd_ = -1;
};

}  // namespace sparsecast::convert_detail
