#pragma once
// IndexSpill: the brick index of a one-process convert kept in an unlinked temporary file while
// the bricks are made, not in RAM. At 8192^3 uint8 the index is 9.6 M entries (307 MB in the
// file's 32-byte encoding), and the tail held it several times over (the levels' vectors, their
// copies, the encoded index, the tail buffer and the writer's copy of it): over 1 GB at the end of
// a convert whose slabs need a few hundred MB. Here each slab's entries are encoded and written
// when the slab ends, and the tail copies them into the output in pieces.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "io/scv_format.hpp"

namespace sparsecast::convert_detail {

class IndexSpill {
 public:
  // An unlinked file in $TMPDIR (else /tmp); throws Error naming the folder where it cannot be made.
  IndexSpill();
  ~IndexSpill();
  IndexSpill(const IndexSpill&) = delete;
  IndexSpill& operator=(const IndexSpill&) = delete;

  // The next `n` entries (in brick-number order) of a channel's level.
  void append(uint32_t channel, uint32_t level, const scv::BrickEntry* entries, size_t n);
  // Hands a channel's level's encoded entries, in order, to `write` in pieces of at most 4 MiB;
  // returns the bytes handed.
  uint64_t copy(uint32_t channel, uint32_t level, const std::function<void(const void*, size_t)>& write) const;
  // Entries appended for (channel, level), and how many of them are empty (bytes == 0).
  uint64_t entries(uint32_t channel, uint32_t level) const;
  uint64_t empty(uint32_t channel, uint32_t level) const;

 private:
  struct Run {
    uint32_t channel, level;
    uint64_t at, count, empty;
  };
  int fd_ = -1;
  std::string dir_;
  uint64_t size_ = 0;
  std::vector<Run> runs_;  // a few per slab: where each slab's entries of each level lie
  std::vector<uint8_t> buffer_;
};

}  // namespace sparsecast::convert_detail
