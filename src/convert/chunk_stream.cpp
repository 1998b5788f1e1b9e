// ChunkStream (chunk_stream.hpp): zstd's streaming API with a stable input buffer.
#define ZSTD_STATIC_LINKING_ONLY  // ZSTD_c_stableInBuffer (zstd >= 1.4.5)
#include "convert/chunk_stream.hpp"

#include <zstd.h>

#include <algorithm>
#include <string>

#include "util/error.hpp"

namespace sparsecast::convert_detail {

namespace {
void check(size_t result) {
  if (ZSTD_isError(result)) throw Error(std::string("zstd compression failed: ") + ZSTD_getErrorName(result));
}
}  // namespace

// Why the frame equals the one-shot frame (ZSTD_compressCCtx of the whole chunk): with the size
// pledged, zstd picks the same parameters from it; with a stable input buffer it compresses in
// place, whole blocks (128 KiB) from the frame's start, one block per call as soon as it is in,
// with the same match state carried from block to block as the one-shot loop; the blocks and the
// window are the same. (Buffered input is copied into a ring buffer and matched across its wrap
// by other code: in a trial its frame of 150 MB came out 91 bytes longer than the one-shot
// frame.) tests/test_convert_bands.cpp compares the two.
void ChunkStream::start(uint8_t* data, size_t bytes, int level) {
  if (!cctx_) cctx_.reset(ZSTD_createCCtx());
  if (!cctx_) throw Error("zstd: cannot create a compression context (out of memory)");
  check(ZSTD_CCtx_reset(cctx_.get(), ZSTD_reset_session_and_parameters));
  check(ZSTD_CCtx_setParameter(cctx_.get(), ZSTD_c_compressionLevel, level));
  check(ZSTD_CCtx_setParameter(cctx_.get(), ZSTD_c_stableInBuffer, 1));
  check(ZSTD_CCtx_setPledgedSrcSize(cctx_.get(), bytes));
  data_ = data;
  bytes_ = bytes;
  pos_ = released_ = 0;
  // What zstd may still read behind the input it has taken: its window (matches reach back at
  // most that far from the end of the block being compressed; 512 KiB at levels <= 1) and the
  // block it has taken without compressing (less than 128 KiB, taken whole at a call that ends
  // mid-block); 1 MiB more for margin. Releasing 300 KiB behind changed frames in a trial; 640
  // KiB did not.
  const ZSTD_compressionParameters p = ZSTD_getCParams(level, bytes, 0);
  keep_ = (size_t(1) << p.windowLog) + 2 * size_t(ZSTD_BLOCKSIZE_MAX) + (size_t(1) << 20);
}

void ChunkStream::compress(size_t ready, bool end, Bytes& out) {
  ZSTD_inBuffer in{data_, ready, pos_};
  for (;;) {
    // Room for the rest in one go (zstd then writes its blocks straight into it); reserve_tail
    // keeps what `out` holds.
    const size_t room = ZSTD_compressBound(ready - in.pos) + ZSTD_CStreamOutSize();
    ZSTD_outBuffer o{out.reserve_tail(room), room, 0};
    const size_t left = ZSTD_compressStream2(cctx_.get(), &o, &in, end ? ZSTD_e_end : ZSTD_e_continue);
    check(left);
    out.commit(o.pos);
    if (end ? left == 0 : in.pos == in.size) break;
  }
  pos_ = in.pos;
  if (pos_ > keep_) {
    release_span(data_, released_, pos_ - keep_);
    released_ = pos_ - keep_;
  }
}

// Never every byte: given the whole input without ZSTD_e_end, zstd compresses the last block as
// one more, and finish() then ends the frame with an empty block, 3 bytes the one-shot frame does
// not have (chunks of a multiple of 128 KiB). Holding back one byte leaves the last block to finish.
void ChunkStream::feed(size_t ready, Bytes& out) {
  ready = std::min(ready, bytes_ ? bytes_ - 1 : 0);
  if (ready > pos_) compress(ready, false, out);
}

void ChunkStream::finish(Bytes& out) {
  compress(bytes_, true, out);
  data_ = nullptr;
}

}  // namespace sparsecast::convert_detail
