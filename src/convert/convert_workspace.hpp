#pragma once
// The converter's buffers and zstd workspace: unzeroed byte buffers, huge-page slab buffers, and
// the per-thread compression contexts shared by all levels of one conversion.
#include <sys/mman.h>
#include <tbb/enumerable_thread_specific.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "convert/brick_converter.hpp"
#include "util/error.hpp"
#include "io/scv_format.hpp"

namespace sparsecast::convert_detail {

class IndexSpill;  // convert/index_spill.hpp

// A growable byte buffer that, unlike std::vector, does not zero what it grows into.
class Bytes {
 public:
  uint8_t* data() { return data_.get(); }
  const uint8_t* data() const { return data_.get(); }
  size_t size() const { return size_; }
  void clear() { size_ = 0; }
  // Room for n more bytes at data() + size(); commit(k) keeps k of them.
  uint8_t* reserve_tail(size_t n) {
    if (size_ + n > capacity_) reserve(std::max(size_ + n, 2 * capacity_));
    return data_.get() + size_;
  }
  void reserve(size_t capacity) {
    if (capacity <= capacity_) return;
    std::unique_ptr<uint8_t[]> grown(new uint8_t[capacity]);
    if (size_) std::memcpy(grown.get(), data_.get(), size_);
    data_ = std::move(grown);
    capacity_ = capacity;
  }
  void commit(size_t n) { size_ += n; }

 private:
  std::unique_ptr<uint8_t[]> data_;
  size_t size_ = 0, capacity_ = 0;
};

// Page-aligned anonymous memory for the slab buffers, the pyramid's child slabs, partial block
// layers and summary chunks, with transparent huge pages requested: bricks gather 64-byte rows
// spread over a 128 MiB slab, and 4 KiB pages made that a TLB miss per row; and on this VM a 4 KiB
// page costs about 11 us to fault in, a 2 MiB one about 0.2 ms (7 ms per 64 MiB against 180 ms).
// Untouched pages cost nothing (no zero-fill pass as with std::vector).
class SlabBuffer {
 public:
  explicit SlabBuffer(size_t bytes) : bytes_(std::max<size_t>(bytes, 1)) {
    void* p = ::mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED)
      throw Error("cannot allocate a " + std::to_string(bytes_ >> 20) + " MiB slab buffer: " + std::strerror(errno));
    ::madvise(p, bytes_, MADV_HUGEPAGE);  // a hint; ignored where THP is off
    data_ = static_cast<uint8_t*>(p);
  }
  ~SlabBuffer() { ::munmap(data_, bytes_); }
  SlabBuffer(const SlabBuffer&) = delete;
  SlabBuffer& operator=(const SlabBuffer&) = delete;
  uint8_t* data() { return data_; }

 private:
  size_t bytes_;
  uint8_t* data_ = nullptr;
};

// Gives back the memory of base[from, to) of a SlabBuffer that will not be read again before it
// is written again (MADV_DONTNEED: untouched, it costs nothing; touched, it faults in zeros),
// whole 2 MiB pages only, so that the next fill of the region is made of huge pages again. The
// partial page at the end is left; a later call starting where this one ended (from = its to)
// releases it, as it reaches back 2 MiB before `from`: callers release a region front to back,
// so what lies before `from` is dead too.
inline void release_span(uint8_t* base, size_t from, size_t to) {
  constexpr uintptr_t kHuge = uintptr_t(2) << 20;
  const uintptr_t lo = reinterpret_cast<uintptr_t>(base) + (from > kHuge ? from - kHuge : 0);
  const uintptr_t begin = (lo + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(base) + to) & ~(kHuge - 1);
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_DONTNEED);
}

struct CCtxDeleter {
  void operator()(ZSTD_CCtx* c) const { ZSTD_freeCCtx(c); }
};

// Per-thread scratch, reused across bricks and levels. Bricks and summary chunks (512 KiB at
// 2048^2) have contexts of their own: zstd sizes a context's tables for the input and shrinks
// one that stays oversized, so a shared one was reallocated (and its pages faulted in) again and
// again.
struct Scratch {
  std::unique_ptr<ZSTD_CCtx, CCtxDeleter> cctx{ZSTD_createCCtx()}, chunk_cctx{ZSTD_createCCtx()};
  std::vector<uint8_t> gather, row_lo, row_hi, window_lo, window_hi, band_rows, summary_pairs;
  Bytes parked;  // LevelBuilder::park_child's frame before it is copied to its exact size
};

// Shared by all levels of one conversion.
struct Workspace {
  int zstd_level = 3;
  scv::PyramidReduction pyramid = scv::PyramidReduction::Mean;
  ConvertBanding banding;
  uint32_t level0_slabs = 0;  // level 0's slab count, for segment_key
  uint32_t channel = 0;       // the channel being converted, for segment_key
  // The one-process convert (convert_channels_to_scv): each level's brick entries go to `spill`
  // as its slabs end, not into LevelBuilder::bricks(); and level 0, whose slab no other level
  // appends inside, appends its bricks after each wave of bands (LevelBuilder::stream_bricks_).
  // Null / false elsewhere (the distributed convert and the in-place index read bricks()).
  IndexSpill* spill = nullptr;
  bool stream_top_bricks = false;
  tbb::enumerable_thread_specific<Scratch> scratch;
  // CRC-32 of a uniform brick depends only on its size and value: computed once per pair.
  std::mutex crc_mutex;
  std::map<std::pair<size_t, uint64_t>, uint32_t> uniform_crc;

  // Appends the zstd frame of `bytes` at `data` to `out`; returns its size. `chunk`: a summary
  // chunk, not a brick: its own context, and level 1. Summary chunks are 10 % of the file and,
  // at level 3, 5 % of the conversion time on the 4 GiB benchmark volume (a 512 KiB chunk gets
  // 768 KiB of match tables, which also pushes the bricks out of L2); level 1 makes the file
  // 0.7 % larger (docs/benchmarks.md).
  size_t compress_into(const void* data, size_t bytes, Bytes& out, bool chunk = false) {
    Scratch& s = scratch.local();
    ZSTD_CCtx* cctx = chunk ? s.chunk_cctx.get() : s.cctx.get();
    if (!cctx) throw Error("zstd: cannot create a compression context (out of memory)");
    const size_t bound = ZSTD_compressBound(bytes);
    const int level = chunk ? chunk_level() : zstd_level;
    const size_t n = ZSTD_compressCCtx(cctx, out.reserve_tail(bound), bound, data, bytes, level);
    if (ZSTD_isError(n)) throw Error(std::string("zstd compression failed: ") + ZSTD_getErrorName(n));
    out.commit(n);
    return n;
  }

  // The summary chunks' level (compress_into, ChunkStream).
  int chunk_level() const { return std::min(zstd_level, 1); }

  uint32_t crc_of_uniform(const uint8_t* voxels, size_t bytes, size_t voxel_bytes) {
    uint64_t bits = 0;
    std::memcpy(&bits, voxels, voxel_bytes);
    const auto key = std::make_pair(bytes, bits);
    {
      std::lock_guard<std::mutex> lock(crc_mutex);
      if (auto it = uniform_crc.find(key); it != uniform_crc.end()) return it->second;
    }
    const uint32_t crc = scv::crc32(voxels, bytes);
    std::lock_guard<std::mutex> lock(crc_mutex);
    uniform_crc.emplace(key, crc);
    return crc;
  }
};

}  // namespace sparsecast::convert_detail
