#pragma once
// The converter's output: a writer thread appending queued pieces to the temporary .scv file.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <algorithm>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "util/atomic_file.hpp"
#include "io/scv_format.hpp"

namespace sparsecast::convert_detail {

// The order in which the one-process convert writes a level's slab: after level-0 slab k it
// writes that slab's bricks and chunks, then those of each coarser level's slab that k completes
// (level l's slab j covers level-0 slabs [j 2^l, (j + 1) 2^l)), level after level. So (k, l,
// part) sorts the pieces as the file holds them; part 0: bricks, 1: chunks of block layers
// finished where two ranks meet, 2: the slab's other chunks. level0_slabs: level 0's slab count.
// Channel after channel (each channel's whole pyramid before the next's), so the channel leads:
// k < 2^32 takes bits 8..39, a channel (< kMaxChannels = 64) bits 48 and up.
inline uint64_t segment_key(uint32_t level, uint32_t slab, int part, uint32_t level0_slabs, uint32_t channel = 0) {
  const uint64_t k = std::min<uint64_t>((uint64_t(slab) + 1) << level, level0_slabs) - 1;
  return (uint64_t(channel) << 48) | (k << 8) | (uint64_t(level) << 2) | uint64_t(part);  // level < 32, part < 4
}

// Appends to the output file, tracking the offset. Writing costs about 1 ns per byte here (the
// page-cache copy), so a writer thread does it while the cores compress the next slab: append()
// queues the bytes (bounded to kMaxQueued) and returns the offset they will have. The brick
// payloads are queued by reference, not copied (append_borrowed; their owner waits with
// wait_written before it reuses them): copies went to fresh memory, and on this VM a fresh 4 KiB
// page costs about 11 us to fault in (2.7 ns per byte, more than compressing it). A write error
// is rethrown by the next append, wait_written or finish.
class Output {
 public:
  Output(const std::string& path, bool force) : file_(path, replace_if(force)) {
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
  uint64_t offset() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return offset_;
  }

  // Segment marks: `key` (segment_key) names the bytes appended from here to the next mark. A
  // distributed convert (parallel_convert.cpp) places each rank's segments where the one-process
  // run writes them; the one-process run records them and ignores them (a few per slab).
  void mark(uint64_t key) {
    std::lock_guard<std::mutex> lock(mutex_);
    marks_.push_back({key, offset_});
  }
  struct Mark {
    uint64_t key, offset;
  };
  const std::vector<Mark>& marks() const { return marks_; }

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
    // Under the lock: the in-place index builds its coarse levels on a second thread
    // (convert/zarr_index.cpp), both appending here.
    std::unique_lock<std::mutex> lock(mutex_);
    if (!piece.size) return offset_;
    wake_producer_.wait(lock, [&] { return offset_ - written_ < kMaxQueued || error_; });
    if (error_) std::rethrow_exception(error_);
    const uint64_t at = offset_;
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
  std::vector<Mark> marks_;
  uint64_t offset_ = 0;
  mutable std::mutex mutex_;
  std::condition_variable wake_writer_, wake_producer_;
  std::deque<Piece> queue_;
  uint64_t written_ = 0;  // bytes in the file (under mutex_); offset_ - written_ are queued
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread writer_;
};

}  // namespace sparsecast::convert_detail
