#include "convert/brick_converter.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <sys/mman.h>
#include <zstd.h>

#include <cerrno>

#include <algorithm>
#include <bit>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <exception>
#include <functional>
#include <thread>
#include <ctime>
#include <future>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <type_traits>
#include <vector>

#include "core/atomic_file.hpp"
#include "core/block_grid.hpp"
#include "core/checked.hpp"
#include "core/error.hpp"
#include "io/scv_format.hpp"

// Throughput notes (docs/benchmarks.md, "Converter"): the work is organised per slab of one brick
// depth, not per slice, so that every phase is one parallel loop with thousands of tasks; raw
// inputs are read by the band tasks themselves, a band's rows at a time, into buffers that stay in
// cache (others: the next slab on another thread while this one is processed); bricks are
// gathered a few at a time so that they are still in L2 when compressed; min/max, summaries and the
// 2x downsampling are typed loops the compiler vectorises (this file is built with -O3); zstd
// contexts are reused per thread (creating one per 64 KiB brick cost more than compressing it);
// uniform ("empty") bricks are neither compressed nor checksummed twice, and neither re-read for
// the summaries of the blocks inside them nor downsampled (for_brick_runs).

namespace sparsecast {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Appends to the output file, tracking the offset. Writing costs about 1 ns per byte here (the
// page-cache copy), so a writer thread does it while the cores compress the next slab: append()
// queues the bytes (bounded to kMaxQueued) and returns the offset they will have. The brick
// payloads are queued by reference, not copied (append_borrowed; their owner waits with
// wait_written before it reuses them): copies went to fresh memory, and on this VM a fresh 4 KiB
// page costs about 11 us to fault in (2.7 ns per byte, more than compressing it). A write error
// is rethrown by the next append, wait_written or finish.
class Output {
 public:
  Output(const std::string& path, bool replace_any) : file_(path, replace_any) {
    const uint8_t zeros[scv::kHeaderBytes] = {};
    file_.write(zeros, sizeof zeros);  // placeholder, rewritten at the end
    offset_ = written_ = sizeof zeros;
    writer_ = std::thread([this] { run(); });
  }
  ~Output() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_writer_.notify_all();
    writer_.join();
  }
  Output(const Output&) = delete;
  Output& operator=(const Output&) = delete;

  // Copies the bytes (the small pieces: summary chunks, indexes, directory, metadata).
  uint64_t append(const void* data, size_t bytes) {
    Piece piece;
    piece.owned.assign(static_cast<const uint8_t*>(data), static_cast<const uint8_t*>(data) + bytes);
    piece.data = piece.owned.data();
    piece.size = bytes;
    return queue(std::move(piece));
  }
  // Queues the bytes without copying them: they must stay unchanged until wait_written(offset
  // returned + bytes) has returned.
  uint64_t append_borrowed(const void* data, size_t bytes) {
    Piece piece;
    piece.data = static_cast<const uint8_t*>(data);
    piece.size = bytes;
    return queue(std::move(piece));
  }
  // Waits until the file holds everything before `end` (an offset append returned, plus size).
  void wait_written(uint64_t end) {
    std::unique_lock<std::mutex> lock(mutex_);
    wake_producer_.wait(lock, [&] { return written_ >= end || error_; });
    if (error_) std::rethrow_exception(error_);
  }
  uint64_t offset() const { return offset_; }

  // Waits until everything queued is in the file; then file() may be used directly.
  void finish() { wait_written(offset_); }
  AtomicFile& file() { return file_; }

 private:
  static constexpr size_t kMaxQueued = size_t(256) << 20;
  struct Piece {
    std::vector<uint8_t> owned;  // empty when borrowed
    const uint8_t* data = nullptr;
    size_t size = 0;
  };

  uint64_t queue(Piece piece) {
    const uint64_t at = offset_;
    if (!piece.size) return at;
    std::unique_lock<std::mutex> lock(mutex_);
    wake_producer_.wait(lock, [&] { return offset_ - written_ < kMaxQueued || error_; });
    if (error_) std::rethrow_exception(error_);
    offset_ += piece.size;
    queue_.push_back(std::move(piece));
    lock.unlock();
    wake_writer_.notify_one();
    return at;
  }

  void run() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_writer_.wait(lock, [&] { return stop_ || !queue_.empty(); });
      // Stopped: after finish() nothing is left; otherwise the conversion failed, its file is
      // discarded, and borrowed pieces may point into buffers about to be freed.
      if (stop_) return;
      Piece piece = std::move(queue_.front());
      queue_.pop_front();
      lock.unlock();
      std::exception_ptr failed;
      if (!error_) try {
          file_.write(piece.data, piece.size);
        } catch (...) {
          failed = std::current_exception();
        }
      lock.lock();
      written_ += piece.size;
      if (failed) error_ = failed;
      wake_producer_.notify_all();
    }
  }

  AtomicFile file_;
  uint64_t offset_ = 0;
  std::mutex mutex_;
  std::condition_variable wake_writer_, wake_producer_;
  std::deque<Piece> queue_;
  uint64_t written_ = 0;  // bytes in the file (under mutex_); offset_ - written_ are queued
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread writer_;
};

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
};

// Shared by all levels of one conversion.
struct Workspace {
  int zstd_level = 3;
  scv::PyramidReduction pyramid = scv::PyramidReduction::Mean;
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
    const int level = chunk ? std::min(zstd_level, 1) : zstd_level;
    const size_t n = ZSTD_compressCCtx(cctx, out.reserve_tail(bound), bound, data, bytes, level);
    if (ZSTD_isError(n)) throw Error(std::string("zstd compression failed: ") + ZSTD_getErrorName(n));
    out.commit(n);
    return n;
  }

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

// Finite-value range of a run of voxels and whether any voxel is non-finite. An empty finite
// range (every voxel non-finite) is lo = +inf, hi = -inf.
struct Range {
  double lo = kInf, hi = -kInf;
  bool non_finite = false;
  void merge(const Range& r) {
    lo = std::min(lo, r.lo);
    hi = std::max(hi, r.hi);
    non_finite |= r.non_finite;
  }
  double min() const { return non_finite ? -kInf : lo; }
  double max() const { return non_finite ? kInf : hi; }
};

// Voxel buffers are byte vectors whose voxel offsets are multiples of sizeof(T) (new[] aligns to
// at least 16), so they are read and written as T arrays.
template <typename T>
const T* as(const uint8_t* p) {
  return reinterpret_cast<const T*>(p);
}
template <typename T>
T* as(uint8_t* p) {
  return reinterpret_cast<T*>(p);
}

// False for NaN and +-Inf; unlike std::isfinite it compiles to vector compares.
template <typename T>
inline bool finite(T v) {
  if constexpr (std::is_floating_point_v<T>)
    return std::fabs(v) <= std::numeric_limits<T>::max();
  else
    return true;
}

template <typename T>
Range range_of(const T* p, size_t n) {
  T lo = std::numeric_limits<T>::max(), hi = std::numeric_limits<T>::lowest();
  bool non_finite = false;
  if constexpr (std::is_floating_point_v<T>) {
    for (size_t i = 0; i < n; ++i) {
      const T v = p[i];
      const bool ok = finite(v);
      non_finite |= !ok;
      lo = ok && v < lo ? v : lo;
      hi = ok && v > hi ? v : hi;
    }
  } else {
    for (size_t i = 0; i < n; ++i) {
      lo = std::min(lo, p[i]);
      hi = std::max(hi, p[i]);
    }
  }
  Range r;
  r.non_finite = non_finite;
  if (lo <= hi) r.lo = double(lo), r.hi = double(hi);  // else no finite voxel: the empty range
  return r;
}

// Element-wise lo = min(lo, p), hi = max(hi, p); a non-finite voxel makes its element
// (-inf, +inf) for good, which is the summary rule of formats/scv.md.
template <typename T>
void accumulate(const T* p, size_t n, T* lo, T* hi) {
  if constexpr (std::is_floating_point_v<T>) {
    constexpr T inf = std::numeric_limits<T>::infinity();
    for (size_t i = 0; i < n; ++i) {
      const T v = p[i];
      const bool ok = finite(v);
      lo[i] = ok ? (v < lo[i] ? v : lo[i]) : -inf;
      hi[i] = ok ? (v > hi[i] ? v : hi[i]) : inf;
    }
  } else {
    for (size_t i = 0; i < n; ++i) {
      lo[i] = std::min(lo[i], p[i]);
      hi[i] = std::max(hi[i], p[i]);
    }
  }
}

// lo/hi = element-wise min/max of lo/hi and `count` rows of n voxels, with accumulate()'s rule
// for non-finite voxels. For integers, blocked over x in strips of four 16-byte vectors (GCC/Clang
// vector extensions; SSE2 on x86-64) so that the running min/max stay in registers while every
// row streams past once; row at a time, they were loaded and stored again for each row.
template <typename T>
void reduce_rows(const T* const* rows, size_t count, size_t n, T* lo, T* hi) {
  size_t x = 0;
  if constexpr (std::is_integral_v<T>) {
    typedef T V __attribute__((vector_size(16)));
    constexpr size_t kLanes = 16 / sizeof(T), kVectors = 4, kStrip = kLanes * kVectors;
    for (; x + kStrip <= n; x += kStrip) {
      V l[kVectors], h[kVectors];
      std::memcpy(l, lo + x, sizeof l);
      std::memcpy(h, hi + x, sizeof h);
      for (size_t r = 0; r < count; ++r)
        for (size_t k = 0; k < kVectors; ++k) {
          V v;
          std::memcpy(&v, rows[r] + x + k * kLanes, sizeof v);
          l[k] = v < l[k] ? v : l[k];
          h[k] = v > h[k] ? v : h[k];
        }
      std::memcpy(lo + x, l, sizeof l);
      std::memcpy(hi + x, h, sizeof h);
    }
  }
  for (size_t r = 0; r < count && x < n; ++r) accumulate(rows[r] + x, n - x, lo + x, hi + x);
}

// Element-wise lo = min(lo, plo), hi = max(hi, phi) of accumulated rows (already +-inf where a
// voxel was non-finite, so plain min/max is right for floats too).
template <typename T>
void merge(const T* plo, const T* phi, size_t n, T* lo, T* hi) {
  for (size_t i = 0; i < n; ++i) {
    lo[i] = plo[i] < lo[i] ? plo[i] : lo[i];
    hi[i] = phi[i] > hi[i] ? phi[i] : hi[i];
  }
}

// w[x] = min (or max) of v[x .. x + 3], for x + 3 < n: two passes of pairwise min/max over
// shifted rows, which the compiler vectorises. A block's x span [x0, x1] (5 or 6 voxels with its
// apron, up to 8 for the last block) is then covered by windows at x0, x0 + 4, ... and x1 - 3
// (overlap does no harm to a min or max): two loads per block instead of a scalar loop over
// every voxel of the span, which was a fifth of the band work.
template <typename T, bool kMax>
void windows_of_four(const T* v, size_t n, T* w) {
  if (n < 4) return;
  for (size_t x = 0; x + 1 < n; ++x) w[x] = kMax ? std::max(v[x], v[x + 1]) : std::min(v[x], v[x + 1]);
  for (size_t x = 0; x + 3 < n; ++x) w[x] = kMax ? std::max(w[x], w[x + 2]) : std::min(w[x], w[x + 2]);
}

// Mean of eight voxels, rounded to nearest (half away from zero, as std::lround) for integers.
template <typename T>
inline T mean8(int32_t sum) {
  if constexpr (std::is_signed_v<T>)
    return T(sum >= 0 ? (sum + 4) >> 3 : -((4 - sum) >> 3));
  else
    return T((sum + 4) >> 3);
}

// One output row of the 2x2x2 mean: rows y0, y1 of slices a and b (equal where clamped).
template <typename T>
void downsample_row(const T* a0, const T* a1, const T* b0, const T* b1, uint32_t width, T* out, uint32_t out_width) {
  const uint32_t pairs = width / 2;  // outputs with two distinct x inputs
  if constexpr (std::is_floating_point_v<T>) {
    // Summed in double in a fixed order: the result does not depend on vectorisation.
    for (uint32_t i = 0; i < out_width; ++i) {
      const uint32_t x0 = 2 * i, x1 = i < pairs ? x0 + 1 : x0;
      double sum = 0;
      for (const T* r : {a0, a1, b0, b1}) {
        sum += double(r[x0]);
        sum += double(r[x1]);
      }
      out[i] = T(sum / 8.0);
    }
  } else {
    // Two passes the vectoriser handles: the vertical sum of the four rows, then pairs along x.
    // For 8-bit voxels the sums (at most 8 x 255) fit 16 bits, which halves the column's memory
    // traffic against 32 bits (the column pass was half of the band's downsampling time).
    using Sum = std::conditional_t<std::is_same_v<T, uint8_t>, uint16_t, int32_t>;
    uint32_t i = 0;
    if constexpr (std::is_same_v<T, uint8_t>) {
      static_assert(std::endian::native == std::endian::little, "the lanes below assume little-endian bytes");
      // 8-bit: 16 input bytes of each row per step, read as eight 16-bit lanes; the low and the
      // high byte of a lane are the voxel pair (x = 2i, 2i + 1), so (lane & 0xff) + (lane >> 8)
      // is the pair's sum, and four rows give the eight-voxel sums, at most 2040, in 16 bits.
      typedef uint16_t V __attribute__((vector_size(16)));
      for (; i + 8 <= pairs; i += 8) {
        V sum = V{} + 4;  // rounding: (sum + 4) >> 3, as mean8
        for (const T* r : {a0, a1, b0, b1}) {
          V v;
          std::memcpy(&v, r + 2 * i, sizeof v);
          sum += (v & 0xff) + (v >> 8);
        }
        sum >>= 3;
        typedef uint8_t Bytes8 __attribute__((vector_size(8)));
        const Bytes8 means = __builtin_convertvector(sum, Bytes8);  // <= 255: exact
        std::memcpy(out + i, &means, sizeof means);
      }
    }
    thread_local std::vector<Sum> column;
    column.resize(width);
    Sum* c = column.data();
    for (uint32_t x = 2 * i; x < width; ++x) c[x] = Sum(Sum(a0[x]) + Sum(a1[x]) + Sum(b0[x]) + Sum(b1[x]));
    for (; i < pairs; ++i) out[i] = mean8<T>(int32_t(c[2 * i]) + int32_t(c[2 * i + 1]));
    if (pairs < out_width) out[pairs] = mean8<T>(2 * int32_t(c[2 * pairs]));  // odd width: clamped onto itself
  }
}

// One output row of the 2x2x2 maximum (arguments as downsample_row). Floats: NaN if any of the
// eight is NaN, as the mean would be, so that the coarse level keeps the fine one's NaN rule.
template <typename T>
void downsample_row_max(const T* a0, const T* a1, const T* b0, const T* b1, uint32_t width, T* out,
                        uint32_t out_width) {
  const uint32_t pairs = width / 2;
  for (uint32_t i = 0; i < out_width; ++i) {
    const uint32_t x0 = 2 * i, x1 = i < pairs ? x0 + 1 : x0;
    T m = a0[x0];
    bool nan = false;
    for (const T* r : {a0, a1, b0, b1})
      for (const uint32_t x : {x0, x1}) {
        const T v = r[x];
        if constexpr (std::is_floating_point_v<T>) nan = nan || v != v;
        m = v > m ? v : m;
      }
    if constexpr (std::is_floating_point_v<T>)
      out[i] = nan ? std::numeric_limits<T>::quiet_NaN() : m;
    else
      out[i] = m;
  }
}

// Reads rows [y, y + rows) of slices [z, z + count) of level 0 into dst, slice after slice (x
// fastest); called by several band tasks at once.
using BandRowReader = std::function<void(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst)>;

// One pyramid level: receives its slices a slab (one brick depth) at a time, writes its bricks
// and block summaries, and feeds its 2x downsampled slices to the next level in slabs of that
// level's brick depth.
//
// A slab is processed in bands of one brick row (brick height x level width x slab depth, 2 MiB
// for 2048-wide uint8): each band task compresses its bricks, summarises the block rows that
// start in it and downsamples the rows it holds, so the band is read from memory once and then
// from cache. Bands are the parallel tasks (64 per slab at 2048^2).
class LevelBuilder {
 public:
  LevelBuilder(const Dims& dims, VoxelType type, Output& out, Workspace& ws, LevelBuilder* next)
      : dims_(dims), type_(type), vs_(voxel_size(type)), brick_(scv::brick_shape_for(type)), out_(out), ws_(ws),
        next_(next) {
    grid_ = make_block_grid(dims, scv::kSummaryBlock);
    for (uint32_t bx = 0; bx < grid_.map[0]; ++bx) {
      uint32_t x0, x1;
      grid_.apron_range(0, bx, x0, x1);
      x_spans_.push_back({x0, x1});
    }
    for (int a = 0; a < 3; ++a) {
      level_.dims[a] = dims[a];
      level_.bricks[a] = checked::ceil_div(dims[a], brick_[a]);
      level_.blocks[a] = grid_.map[a];
    }
    slice_bytes_ = size_t(dims[0]) * dims[1] * vs_;
    bricks_.resize(level_.brick_count());
    summaries_.resize(level_.blocks[2]);
    if (next_) {
      child_dims_ = scv::next_level_dims(dims_);
      child_slice_bytes_ = size_t(child_dims_[0]) * child_dims_[1] * vs_;
      child_slab_ = std::make_unique<SlabBuffer>(child_slice_bytes_ * std::min(brick_[2], child_dims_[2]));
    }
    // A slab of d slices touches the layers whose apron [4b - 1, 4b + 4] meets it: at most
    // d / 4 + 2 of them.
    chunk_bytes_ = scv::summary_chunk_bytes(level_, type_);
    chunk_slots_ = brick_[2] / scv::kSummaryBlock + 2;
    chunk_area_ = std::make_unique<SlabBuffer>(chunk_bytes_ * chunk_slots_);
  }

  uint32_t slab_depth() const { return brick_[2]; }
  size_t slice_bytes() const { return slice_bytes_; }

  // Slices [z0, z0 + count) at `slab`: one brick layer, so z0 is a multiple of the brick depth
  // and count is the brick depth, or what is left at the end of the level.
  void push_slab(const uint8_t* slab, uint32_t z0, uint32_t count) { process_slab(slab, nullptr, z0, count); }

  // The same slices, read by each band task itself, just the rows it needs: the rows then come
  // to the task once, into a buffer that stays in cache.
  void push_slab_rows(const BandRowReader& read, uint32_t z0, uint32_t count) { process_slab(nullptr, &read, z0, count); }

 private:
  void process_slab(const uint8_t* slab, const BandRowReader* read, uint32_t z0, uint32_t count) {
    if (z0 != next_z_ || z0 % brick_[2] != 0 || (count != brick_[2] && z0 + count != dims_[2]))
      throw Error("internal error: slab out of order");
    next_z_ = z0 + count;
    const bool last = next_z_ == dims_[2];
    const size_t row_bytes = size_t(dims_[0]) * vs_;
    const Slab whole{slab, z0, count, 0, slice_bytes_, row_bytes};
    plan_layers(whole, last);
    const uint32_t bands = level_.bricks[1];
    // The bricks and chunks of two slabs back are in the file before their buffers are reused
    // (the writer thread writes them from these buffers; usually long done).
    SlabOut& set = slab_out_[slab_parity_];
    slab_parity_ ^= 1;
    current_ = &set;
    out_.wait_written(set.end);
    set.bands.resize(bands);
    scv::visit_voxel_type(type_, [&](auto tag) {
      using T = decltype(tag);
      tbb::parallel_for(uint32_t(0), bands, [&](uint32_t band) {
        Slab s = whole;
        if (read) {
          uint32_t y0, y1;
          band_rows_read(band, y0, y1);
          std::vector<uint8_t>& rows = ws_.scratch.local().band_rows;
          rows.resize(size_t(y1 - y0) * row_bytes * count);
          (*read)(z0, count, y0, y1 - y0, rows.data());
          s = Slab{rows.data(), z0, count, y0, size_t(y1 - y0) * row_bytes, row_bytes};
        }
        make_band_bricks<T>(s, band);
        summarise_band<T>(s, band);
        if (next_) downsample_band<T>(s, band);
      });
    });
    append_bricks(z0 / brick_[2]);
    finish_layers();
    set.end = out_.offset();
    if (next_) feed_child(z0, count, last);
  }

 public:
  void write_indexes() {
    std::vector<uint8_t> bytes(bricks_.size() * scv::kBrickEntryBytes);
    for (size_t i = 0; i < bricks_.size(); ++i) scv::encode_brick_entry(bricks_[i], &bytes[i * scv::kBrickEntryBytes]);
    level_.brick_index_offset = out_.append(bytes.data(), bytes.size());
    bytes.assign(summaries_.size() * scv::kSummaryEntryBytes, 0);
    for (size_t i = 0; i < summaries_.size(); ++i)
      scv::encode_summary_entry(summaries_[i], &bytes[i * scv::kSummaryEntryBytes]);
    level_.summary_index_offset = out_.append(bytes.data(), bytes.size());
  }

  const scv::Level& level() const { return level_; }
  const std::vector<scv::BrickEntry>& bricks() const { return bricks_; }
  const Range& value_range() const { return range_; }
  bool complete() const { return next_z_ == dims_[2] && layers_done_ == level_.blocks[2]; }

 private:
  // The slices [z0, z0 + count) a band task reads: a whole slab in memory (rows from 0, slices
  // slice_bytes_ apart) or the band's own rows read from the source (rows from y_first).
  struct Slab {
    const uint8_t* data;
    uint32_t z0, count;
    uint32_t y_first = 0;
    size_t slice_stride = 0, row_bytes = 0;
    const uint8_t* row(uint32_t z, uint32_t y) const {
      return data + size_t(z - z0) * slice_stride + size_t(y - y_first) * row_bytes;
    }
  };
  // The bricks of one band (brick row) of the current slab; reused, so capacity is kept.
  struct BandOut {
    Bytes payload;  // the band's non-empty bricks, compressed, back to back
    std::vector<scv::BrickEntry> entries;  // offset: relative to the band's payload
    std::vector<uint8_t> uniform;  // per brick: all one voxel value (no payload)
    Range range;
    uint64_t raw = 0;
  };
  // A block layer with slices in the current slab. `complete`: its whole z apron is available
  // now, and the band tasks write its (min, max) pairs into chunk(position); otherwise
  // they accumulate the slab's slices into partial_pool_[partial] (one (min, max) per (x, y)),
  // which the next slab starts from. Both pools keep their memory across slabs.
  struct Layer {
    uint32_t index = 0, z_first = 0, z_last = 0;  // apron slices within this slab
    bool complete = false, has_partial = false;
    int partial = -1;
  };
  struct Partial {
    int layer = -1;  // -1: free
    std::unique_ptr<SlabBuffer> lo, hi;  // one slice each
  };

  // Summary chunk of layers_[position] (the pairs of one block layer).
  uint8_t* chunk(size_t position) { return chunk_area_->data() + position * chunk_bytes_; }

  int find_partial(uint32_t layer) const {
    for (size_t i = 0; i < partial_pool_.size(); ++i)
      if (partial_pool_[i].layer == int(layer)) return int(i);
    return -1;
  }

  void plan_layers(const Slab& s, bool last) {
    layers_.clear();
    const uint32_t z_end = s.z0 + s.count;
    for (uint32_t b = layers_done_; b < level_.blocks[2]; ++b) {
      uint32_t lz0, lz1;
      grid_.apron_range(2, b, lz0, lz1);
      if (lz0 >= z_end) break;
      Layer layer;
      layer.index = b;
      layer.z_first = std::max(lz0, s.z0);
      layer.z_last = std::min(lz1, z_end - 1);
      layer.complete = lz1 < z_end || last;
      layer.partial = find_partial(b);
      layer.has_partial = layer.partial >= 0;
      if (!layer.complete && !layer.has_partial) {
        for (size_t i = 0; i < partial_pool_.size() && layer.partial < 0; ++i)
          if (partial_pool_[i].layer < 0) layer.partial = int(i);
        if (layer.partial < 0) {
          layer.partial = int(partial_pool_.size());
          partial_pool_.emplace_back();
        }
        Partial& p = partial_pool_[layer.partial];
        p.layer = int(b);
        if (!p.lo) p.lo = std::make_unique<SlabBuffer>(slice_bytes_), p.hi = std::make_unique<SlabBuffer>(slice_bytes_);
      }
      if (layers_.size() == chunk_slots_) throw Error("internal error: more block layers in a slab than planned");
      layers_.push_back(layer);
    }
  }

  // Gathers the band's bricks a few at a time (kGatherBytes: the group stays in L2 while it is
  // ranged and compressed; gathering the whole band at once made every store a miss) with
  // row-piece copies of 64 or 128 bytes per brick, then per brick: range, uniformity, CRC, zstd.
  static constexpr size_t kGatherBytes = 256 << 10;
  template <typename T>
  void make_band_bricks(const Slab& s, uint32_t band) {
    const uint32_t nx = level_.bricks[0];
    const uint32_t y0 = band * brick_[1], h = std::min(brick_[1], dims_[1] - y0);
    const size_t full_row = size_t(brick_[0]) * sizeof(T);
    const size_t full_brick = full_row * h * s.count;
    const uint32_t last_w = dims_[0] - (nx - 1) * brick_[0];
    const size_t last_row = size_t(last_w) * sizeof(T);
    const uint32_t group = uint32_t(std::max<size_t>(1, kGatherBytes / full_brick));
    std::vector<uint8_t>& gather = ws_.scratch.local().gather;
    gather.resize(full_brick * std::min(group, nx));

    BandOut& out = current_->bands[band];
    out.payload.clear();
    // Room for the worst case at once (only what is written is ever touched): grown in steps, the
    // buffer was copied into fresh pages each time, and fresh pages are dear here (Output).
    out.payload.reserve(size_t(nx) * ZSTD_compressBound(full_brick));
    out.entries.assign(nx, scv::BrickEntry{});
    out.uniform.assign(nx, 0);
    out.range = Range{};
    out.raw = 0;
    for (uint32_t g0 = 0; g0 < nx; g0 += group) {
      const uint32_t g1 = std::min(nx, g0 + group);
      const bool narrow_last = g1 == nx;  // the level's last brick column may be narrower
      // Brick g0 + i starts at i * full_brick; the last one of the level has rows of last_row
      // bytes.
      auto copy_rows = [&](auto bytes) {
        for (uint32_t z = 0; z < s.count; ++z)
          for (uint32_t y = 0; y < h; ++y) {
            const uint8_t* src = s.row(s.z0 + z, y0 + y) + size_t(g0) * full_row;
            uint8_t* dst = gather.data() + (size_t(z) * h + y) * full_row;
            const uint32_t full = g1 - g0 - (narrow_last ? 1 : 0);
            for (uint32_t i = 0; i < full; ++i)
              std::memcpy(dst + i * full_brick, src + i * full_row, bytes);
            if (narrow_last)
              std::memcpy(gather.data() + full * full_brick + (size_t(z) * h + y) * last_row,
                          src + full * full_row, last_row);
          }
      };
      if (full_row == 64)
        copy_rows(std::integral_constant<size_t, 64>{});
      else if (full_row == 128)
        copy_rows(std::integral_constant<size_t, 128>{});
      else
        copy_rows(full_row);

      for (uint32_t bx = g0; bx < g1; ++bx) {
        const uint8_t* voxels = gather.data() + (bx - g0) * full_brick;
        const size_t bytes = bx + 1 < nx ? full_brick : last_row * h * s.count;
        const Range r = range_of(as<T>(voxels), bytes / sizeof(T));
        // Uniform: lo == hi, and for floats also bit-equal (+0 and -0 compare equal).
        const bool uniform = !r.non_finite && r.lo == r.hi &&
                             (!std::is_floating_point_v<T> ||
                              std::memcmp(voxels, voxels + sizeof(T), bytes - sizeof(T)) == 0);
        scv::BrickEntry& e = out.entries[bx];
        e.min = r.min();
        e.max = r.max();
        out.range.merge(r);
        out.raw += bytes;
        if (uniform) {
          out.uniform[bx] = 1;
          e.crc = ws_.crc_of_uniform(voxels, bytes, sizeof(T));  // no payload: CRC of the voxels
        } else {
          e.offset = out.payload.size();
          const size_t n = ws_.compress_into(voxels, bytes, out.payload);
          e.bytes = uint32_t(n);
          e.crc = scv::crc32(out.payload.data() + e.offset, n);
        }
      }
    }
  }

  // Calls busy(x0, x1) for each run of non-uniform bricks of the band and flat(x0, x1, v) for
  // each uniform brick of value v, with [x0, x1) the voxel columns they cover. A uniform brick
  // holds no voxel but v (bit for bit for floats, and never a non-finite one), so any min, max
  // or mean taken inside it is v: those are written without reading the slab.
  template <typename T, typename Busy, typename Flat>
  void for_brick_runs(uint32_t band, Busy&& busy, Flat&& flat) const {
    const BandOut& out = current_->bands[band];
    const uint32_t nx = level_.bricks[0], w = brick_[0], dx = dims_[0];
    for (uint32_t bx = 0; bx < nx;) {
      if (out.uniform[bx]) {
        flat(bx * w, std::min(dx, (bx + 1) * w), T(out.entries[bx].min));
        ++bx;
        continue;
      }
      uint32_t end = bx;
      while (end < nx && !out.uniform[end]) ++end;
      busy(bx * w, std::min(dx, end * w));
      bx = end;
    }
  }

  // Rows [y0, y1) of the band of brick row `band`.
  void band_rows(uint32_t band, uint32_t& y0, uint32_t& y1) const {
    y0 = band * brick_[1];
    y1 = std::min(dims_[1], y0 + brick_[1]);
  }

  // Rows [y0, y1) a band task reads: its own rows and the y aprons of the block rows that start
  // in it (one row above; below, up to the level's last row for the level's last block row).
  void band_rows_read(uint32_t band, uint32_t& y0, uint32_t& y1) const {
    band_rows(band, y0, y1);
    const uint32_t by0 = y0 / scv::kSummaryBlock;
    const uint32_t by1 = std::min(level_.blocks[1], (y1 + scv::kSummaryBlock - 1) / scv::kSummaryBlock);
    if (by0 < by1) {
      uint32_t first, last;
      grid_.apron_range(1, by0, first, last);
      y0 = std::min(y0, first);
      grid_.apron_range(1, by1 - 1, first, last);
      y1 = std::max(y1, last + 1);
    }
  }

  // Block rows that start in this band (block rows are 4 voxels, brick rows 16 or 32), for every
  // layer of the slab: complete layers get their (min, max) pairs, the others accumulate this
  // slab's slices into the partial rows of the band.
  template <typename T>
  void summarise_band(const Slab& s, uint32_t band) {
    uint32_t ry0, ry1;
    band_rows(band, ry0, ry1);
    const uint32_t dx = dims_[0], bx_count = level_.blocks[0];
    const uint32_t by0 = ry0 / scv::kSummaryBlock;
    const uint32_t by1 = std::min(level_.blocks[1], (ry1 + scv::kSummaryBlock - 1) / scv::kSummaryBlock);
    Scratch& scratch = ws_.scratch.local();
    scratch.row_lo.resize(size_t(dx) * sizeof(T));
    scratch.row_hi.resize(size_t(dx) * sizeof(T));
    T* lo = as<T>(scratch.row_lo.data());
    T* hi = as<T>(scratch.row_hi.data());
    scratch.window_lo.resize(size_t(dx) * sizeof(T));
    scratch.window_hi.resize(size_t(dx) * sizeof(T));
    T* wlo = as<T>(scratch.window_lo.data());
    T* whi = as<T>(scratch.window_hi.data());
    scratch.summary_pairs.resize(size_t(bx_count) * 2 * sizeof(T));
    T* pairs = as<T>(scratch.summary_pairs.data());
    std::vector<const T*> rows, shifted;
    for (size_t position = 0; position < layers_.size(); ++position) {
      const Layer& layer = layers_[position];
      T* plo = layer.partial >= 0 ? as<T>(partial_pool_[layer.partial].lo->data()) : nullptr;
      T* phi = layer.partial >= 0 ? as<T>(partial_pool_[layer.partial].hi->data()) : nullptr;
      if (!layer.complete) {
        for (uint32_t y = ry0; y < ry1; ++y) {
          T* l = plo + size_t(y) * dx;
          T* h = phi + size_t(y) * dx;
          if (!layer.has_partial) {
            std::fill(l, l + dx, std::numeric_limits<T>::max());
            std::fill(h, h + dx, std::numeric_limits<T>::lowest());
          }
          rows.clear();
          for (uint32_t z = layer.z_first; z <= layer.z_last; ++z) rows.push_back(as<T>(s.row(z, y)));
          reduce_rows(rows.data(), rows.size(), dx, l, h);
        }
        continue;
      }
      for (uint32_t by = by0; by < by1; ++by) {
        uint32_t y0, y1;
        grid_.apron_range(1, by, y0, y1);
        std::fill(lo, lo + dx, std::numeric_limits<T>::max());
        std::fill(hi, hi + dx, std::numeric_limits<T>::lowest());
        rows.clear();
        for (uint32_t y = y0; y <= y1; ++y) {
          if (layer.has_partial) merge(plo + size_t(y) * dx, phi + size_t(y) * dx, dx, lo, hi);
          for (uint32_t z = layer.z_first; z <= layer.z_last; ++z) rows.push_back(as<T>(s.row(z, y)));
        }
        // The block row's apron rows inside this band and the layer's apron inside this slab
        // (no partial): the apron box lies in the band's bricks, so uniform ones are not read.
        if (!layer.has_partial && y0 >= ry0 && y1 < ry1) {
          for_brick_runs<T>(
              band,
              [&](uint32_t x0, uint32_t x1) {
                shifted.resize(rows.size());
                for (size_t r = 0; r < rows.size(); ++r) shifted[r] = rows[r] + x0;
                reduce_rows(shifted.data(), shifted.size(), x1 - x0, lo + x0, hi + x0);
              },
              [&](uint32_t x0, uint32_t x1, T v) {
                std::fill(lo + x0, lo + x1, v);
                std::fill(hi + x0, hi + x1, v);
              });
        } else {
          reduce_rows(rows.data(), rows.size(), dx, lo, hi);
        }
        windows_of_four<T, false>(lo, dx, wlo);
        windows_of_four<T, true>(hi, dx, whi);
        for (uint32_t bx = 0; bx < bx_count; ++bx) {
          const auto [x0, x1] = x_spans_[bx];
          T m, M;
          if (x1 - x0 >= 3) {  // a span of at least four voxels: windows (floats: NaN-free here,
            m = wlo[x1 - 3];   // non-finite voxels are already +-inf in lo/hi)
            M = whi[x1 - 3];
            for (uint32_t x = x0; x + 3 < x1; x += 4) m = std::min(m, wlo[x]), M = std::max(M, whi[x]);
          } else {
            m = lo[x0], M = hi[x0];
            for (uint32_t x = x0 + 1; x <= x1; ++x) m = std::min(m, lo[x]), M = std::max(M, hi[x]);
          }
          pairs[2 * bx] = m;
          pairs[2 * bx + 1] = M;
        }
        scv::encode_summary_pairs(pairs, bx_count, chunk(position) + size_t(by) * bx_count * 2 * sizeof(T));
      }
    }
  }

  // Writes the summary chunks of the layers completed by this slab, in layer order.
  void finish_layers() {
    std::vector<Bytes>& packed = current_->packed;
    if (packed.size() < layers_.size()) packed.resize(layers_.size());
    std::vector<uint32_t> crcs(layers_.size());
    tbb::parallel_for(size_t(0), layers_.size(), [&](size_t i) {
      if (!layers_[i].complete) return;
      packed[i].clear();
      packed[i].reserve(ZSTD_compressBound(chunk_bytes_));
      ws_.compress_into(chunk(i), chunk_bytes_, packed[i], true);
      crcs[i] = scv::crc32(packed[i].data(), packed[i].size());
    });
    for (size_t i = 0; i < layers_.size(); ++i) {
      if (!layers_[i].complete) continue;
      if (layers_[i].index != layers_done_) throw Error("internal error: block layers out of order");
      scv::SummaryEntry& e = summaries_[layers_done_++];
      e.crc = crcs[i];
      e.bytes = uint32_t(packed[i].size());
      e.offset = out_.append_borrowed(packed[i].data(), packed[i].size());
      if (layers_[i].partial >= 0) partial_pool_[layers_[i].partial].layer = -1;  // free for reuse
    }
    layers_.clear();
    if (next_z_ == dims_[2]) partial_pool_.clear(), chunk_area_.reset();
  }

  // One write per band; bricks in brick-number order.
  void append_bricks(uint32_t bz) {
    const uint32_t nx = level_.bricks[0];
    const size_t per_layer = size_t(nx) * level_.bricks[1];
    for (uint32_t band = 0; band < level_.bricks[1]; ++band) {
      BandOut& out = current_->bands[band];
      const uint64_t base = out_.append_borrowed(out.payload.data(), out.payload.size());
      for (uint32_t bx = 0; bx < nx; ++bx) {
        scv::BrickEntry& e = bricks_[size_t(bz) * per_layer + size_t(band) * nx + bx];
        e = out.entries[bx];
        if (e.bytes) e.offset += base;
        level_.compressed_bytes += e.bytes;
      }
      level_.raw_bytes += out.raw;
      range_.merge(out.range);  // the level's value range, from its bricks
    }
  }

  // Level l + 1 voxel = mean (or, with --pyramid max, maximum) of the 2x2x2 voxels of level l,
  // indices clamped to the level; a uniform run's mean and maximum are its value. The
  // slab starts at an even z (a multiple of the brick depth); only the level's last slab can
  // have an odd count, and its last slice pairs with itself. This band makes the child rows j
  // with 2j in the band (brick heights are even).
  template <typename T>
  void downsample_band(const Slab& s, uint32_t band) {
    uint32_t ry0, ry1;
    band_rows(band, ry0, ry1);
    const uint32_t child_count = (s.count + 1) / 2, slot0 = s.z0 / 2 - child_filled_z0_;
    const uint32_t j0 = ry0 / 2, j1 = std::min(child_dims_[1], (ry1 + 1) / 2);
    for (uint32_t k = 0; k < child_count; ++k) {
      const uint32_t za = s.z0 + 2 * k, zb = s.z0 + std::min(2 * k + 1, s.count - 1);
      T* out = as<T>(child_slab_->data() + size_t(slot0 + k) * child_slice_bytes_);
      for (uint32_t j = j0; j < j1; ++j) {
        const uint32_t ya = 2 * j, yb = std::min(2 * j + 1, dims_[1] - 1);
        const T *a0 = as<T>(s.row(za, ya)), *a1 = as<T>(s.row(za, yb));
        const T *b0 = as<T>(s.row(zb, ya)), *b1 = as<T>(s.row(zb, yb));
        T* row = out + size_t(j) * child_dims_[0];
        // x0 is even (a multiple of the brick width); only the level's last run can have an odd
        // width, and its last output then pairs a voxel with itself, as at the level's edge.
        for_brick_runs<T>(
            band,
            [&](uint32_t x0, uint32_t x1) {
              if (ws_.pyramid == scv::PyramidReduction::Max)
                downsample_row_max(a0 + x0, a1 + x0, b0 + x0, b1 + x0, x1 - x0, row + x0 / 2,
                                   (x1 + 1) / 2 - x0 / 2);
              else
                downsample_row(a0 + x0, a1 + x0, b0 + x0, b1 + x0, x1 - x0, row + x0 / 2,
                               (x1 + 1) / 2 - x0 / 2);
            },
            [&](uint32_t x0, uint32_t x1, T v) { std::fill(row + x0 / 2, row + (x1 + 1) / 2, v); });
      }
    }
  }

  // Hands the child slab to the next level once it holds one brick depth (or the level's end).
  void feed_child(uint32_t z0, uint32_t count, bool last) {
    const uint32_t filled_to = (z0 + count + 1) / 2;
    const uint32_t depth = next_->slab_depth();
    if (filled_to - child_filled_z0_ == depth || (last && filled_to > child_filled_z0_)) {
      next_->push_slab(child_slab_->data(), child_filled_z0_, filled_to - child_filled_z0_);
      child_filled_z0_ = filled_to;
    }
    if (last) {
      child_slab_.reset();
    }
  }

  Dims dims_;
  VoxelType type_;
  size_t vs_;
  Dims brick_;
  Output& out_;
  Workspace& ws_;
  LevelBuilder* next_;
  scv::Level level_;
  BlockGrid grid_;
  std::vector<std::pair<uint32_t, uint32_t>> x_spans_;  // apron x range of each block column
  size_t slice_bytes_ = 0;
  std::vector<Layer> layers_;  // block layers touching the current slab
  std::vector<Partial> partial_pool_;  // layers continuing into the next slab (at most two)
  // Summary chunks of the layers of a slab, chunk_slots_ of chunk_bytes_.
  size_t chunk_bytes_ = 0, chunk_slots_ = 0;
  std::unique_ptr<SlabBuffer> chunk_area_;
  Dims child_dims_{};
  size_t child_slice_bytes_ = 0;
  std::unique_ptr<SlabBuffer> child_slab_;  // next level's slices [child_filled_z0_, ...)
  uint32_t child_filled_z0_ = 0;
  // What two consecutive slabs hand to the writer thread, in turn: one set is written while the
  // next slab fills the other. `end`: the file offset after that slab's last piece.
  struct SlabOut {
    std::vector<BandOut> bands;
    std::vector<Bytes> packed;
    uint64_t end = 0;
  };
  SlabOut slab_out_[2];
  int slab_parity_ = 0;
  SlabOut* current_ = nullptr;  // the set of the slab being processed
  std::vector<scv::BrickEntry> bricks_;
  std::vector<scv::SummaryEntry> summaries_;
  uint32_t next_z_ = 0, layers_done_ = 0;
  Range range_;
};

}  // namespace

ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options) {
  const VolumeInfo info = source.info();
  // Whatever the source (OpenVDB bounding boxes, OME-XML sizes): sizes and spacing that the
  // reader would refuse (decode_header) are refused before anything is written.
  checked::volume_bytes(info.dims, info.type, source.description() + ": volume " + format_dims(info.dims));
  const Vec3 spacing = options.spacing ? *options.spacing : info.spacing;
  for (int a = 0; a < 3; ++a)
    if (!(std::isfinite(spacing[a]) && spacing[a] > 0))
      throw Error(source.description() + ": spacing " + std::to_string(spacing[a]) + " is not finite and > 0");
  scv::Header header;
  header.type = info.type;
  header.dims = info.dims;
  header.brick = scv::brick_shape_for(info.type);
  header.level_count = scv::level_count_for(info.dims, header.brick);
  header.spacing = options.spacing ? *options.spacing : info.spacing;
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(info.origin[a])) throw Error(source.description() + ": the origin is not finite");
  header.origin = info.origin;

  // Declared before `out`, so destroyed after it: the writer thread is stopped before the
  // buffers it may still be writing from (borrowed pieces) are freed.
  std::vector<std::unique_ptr<LevelBuilder>> levels(header.level_count);
  Output out(output, options.replace_output);
  Workspace workspace;
  workspace.zstd_level = options.zstd_level;
  workspace.pyramid = options.pyramid;
  header.pyramid = options.pyramid;
  Dims d = info.dims;
  std::vector<Dims> level_dims;
  for (uint32_t l = 0; l < header.level_count; ++l, d = scv::next_level_dims(d)) level_dims.push_back(d);
  for (int l = int(header.level_count) - 1; l >= 0; --l)
    levels[l] = std::make_unique<LevelBuilder>(level_dims[l], info.type, out, workspace,
                                               l + 1 < int(header.level_count) ? levels[l + 1].get() : nullptr);

  LevelBuilder& top = *levels[0];
  const uint32_t depth = top.slab_depth(), total = info.dims[2];
  if (source.reads_rows()) {
    // Each band task reads its own rows: pread copies them from the page cache into a buffer that
    // stays in cache. On the 4 GiB benchmark volume a mapping of the page cache read at 3.5 GB/s
    // on this VM and pread into a cache-sized buffer at 17 GB/s (docs/benchmarks.md).
    const BandRowReader read = [&source](uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) {
      source.read_rows(z, count, y, rows, dst);
    };
    for (uint32_t z = 0; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z);
      top.push_slab_rows(read, z, count);
      if (options.progress) options.progress(z + count, total);
    }
  } else {
    // Double-buffered: slab k + 1 is read on another thread while slab k is processed.
    auto current = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total));
    auto next = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total));
    std::future<void> reading;  // declared after the buffers: its destructor waits for the read
    source.read_slices(0, std::min(depth, total), current->data());
    for (uint32_t z = 0; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z), z_next = z + count;
      if (z_next < total)
        reading = std::async(std::launch::async, [&source, dst = next->data(), z_next, n = std::min(depth, total - z_next)] {
          source.read_slices(z_next, n, dst);
        });
      top.push_slab(current->data(), z, count);
      if (reading.valid()) reading.get();  // rethrows a read error
      std::swap(current, next);
      if (options.progress) options.progress(z_next, total);
    }
  }
  for (const auto& level : levels)
    if (!level->complete()) throw Error("internal error: pyramid level incomplete");

  for (auto& level : levels) level->write_indexes();
  const Range& range = levels[0]->value_range();
  header.value_min = std::isfinite(range.lo) ? range.lo : 0.0;
  header.value_max = std::isfinite(range.hi) ? range.hi : 0.0;

  std::time_t now = std::time(nullptr);
  char created[32];
  std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  nlohmann::json meta{{"source", source.description()}, {"converter", "sparsecast 0.1.0"}, {"created", created}};
  if (nlohmann::json extra = source.metadata(); extra.is_object() && !extra.empty()) meta["source_metadata"] = extra;
  const std::string metadata = meta.dump();
  const uint64_t metadata_offset = out.append(metadata.data(), metadata.size());
  scv::Directory directory{{}, metadata_offset, metadata.size()};
  ConvertStats stats;
  for (uint32_t l = 0; l < header.level_count; ++l) {
    directory.levels.push_back(levels[l]->level());
    stats.bricks += levels[l]->bricks().size();
    for (const auto& b : levels[l]->bricks()) stats.empty_bricks += b.bytes == 0;
  }
  const std::vector<uint8_t> dir = scv::encode_directory(directory);
  header.directory_offset = out.append(dir.data(), dir.size());
  stats.output_bytes = out.offset();

  out.finish();
  uint8_t header_bytes[scv::kHeaderBytes];
  scv::encode_header(header, header_bytes);
  // fseeko flushes what stdio still buffers: on a full disk that write is what fails (ENOSPC),
  // so say why, as a failed write does ("cannot seek" read as an internal error).
  if (fseeko(out.file().handle(), 0, SEEK_SET) != 0)
    throw Error("writing '" + output + "' failed: " + std::strerror(errno) + " (partial output removed)");
  out.file().write(header_bytes, sizeof header_bytes);
  out.file().commit();
  stats.input_bytes = info.byte_size();
  stats.levels = header.level_count;
  stats.value_min = header.value_min;
  stats.value_max = header.value_max;
  return stats;
}

}  // namespace sparsecast
