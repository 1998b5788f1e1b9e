#pragma once
// Where a rank's pieces of a distributed convert go in the one file (parallel_convert.cpp): its
// spool's segments (runs of pieces between two segment marks), placed by every rank's list in
// segment_key order, and the copy of each into the shared temporary file.
#include <cstdint>
#include <string>
#include <vector>

#include "convert/convert_output.hpp"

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
