#pragma once
// ChunkStream: a summary chunk compressed while its block rows are still being written, so that
// only the rows zstd may still read stay in memory, not the whole chunk (150 MB for one layer of
// a 34640^2 uint8 slice). The frame is byte for byte the one Workspace::compress_into(chunk =
// true) makes of the whole chunk at once (tests/test_convert_bands.cpp checks them against each
// other).
#include <zstd.h>

#include <cstddef>
#include <cstdint>
#include <memory>

#include "convert/convert_workspace.hpp"

namespace sparsecast::convert_detail {

class ChunkStream {
 public:
  // A new frame of the `bytes` bytes at `data`, at zstd `level`: the memory stays at that
  // address until finish() (zstd reads it in place), its pages released as the frame passes them.
  void start(uint8_t* data, size_t bytes, int level);
  // The first `ready` bytes are final: zstd compresses the whole blocks among them into `out`
  // (all but the chunk's last block, left to finish), and the pages it will not read again are
  // released (their contents are lost).
  void feed(size_t ready, Bytes& out);
  // Every byte is final: compresses the rest and ends the frame.
  void finish(Bytes& out);
  bool active() const { return data_ != nullptr; }

 private:
  void compress(size_t ready, bool end, Bytes& out);
  std::unique_ptr<ZSTD_CCtx, CCtxDeleter> cctx_;
  uint8_t* data_ = nullptr;
  size_t bytes_ = 0, pos_ = 0, released_ = 0, keep_ = 0;
};

}  // namespace sparsecast::convert_detail
