// The summary chunks compressed as they are written (ChunkStream) into the same zstd frames as
// compressed whole.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <string>

#include "convert/chunk_stream.hpp"
#include "convert/convert_workspace.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using convert_detail::Bytes;
using convert_detail::ChunkStream;
using convert_detail::SlabBuffer;
using convert_detail::Workspace;

// Bytes like summary chunks (runs, repeats, noise), a frame compressed whole against the same
// bytes streamed in pieces of every size (some empty, some past the end), at the levels chunks
// use. The streamed buffer's pages behind the frame are released as it goes, so a frame that read
// back into them would differ: the first 2 MiB page reading zeros afterwards shows they were.
TEST(ConvertChunkStream, FramesEqualTheFrameOfTheWholeChunk) {
  std::mt19937_64 rng(7);
  for (const size_t bytes : {size_t(1), size_t(1000), size_t(300) << 10, size_t(9) << 20})
    for (const int level : {1, -3, 0}) {
      SlabBuffer buffer(bytes);
      uint8_t* data = buffer.data();
      for (size_t i = 0; i < bytes; ++i)
        data[i] = rng() % 8 == 0 ? uint8_t(rng()) : i > 5000 ? data[i - 4000 - rng() % 3] : uint8_t(i / 64);
      Workspace ws;
      ws.zstd_level = level;
      Bytes whole;
      ws.compress_into(data, bytes, whole, true);
      Bytes streamed;
      ChunkStream stream;
      stream.start(data, bytes, ws.chunk_level());
      for (size_t ready = 0; ready < bytes;) {
        ready += rng() % 3 == 0 ? 0 : rng() % (bytes / 4 + 2);
        stream.feed(ready, streamed);
      }
      stream.finish(streamed);
      SCOPED_TRACE(std::to_string(bytes) + " bytes, level " + std::to_string(level));
      ASSERT_EQ(streamed.size(), whole.size());
      EXPECT_EQ(std::memcmp(streamed.data(), whole.data(), whole.size()), 0);
      if (bytes >= (size_t(9) << 20)) {
        const uintptr_t page = (reinterpret_cast<uintptr_t>(data) + (size_t(2) << 20) - 1) & ~((uintptr_t(2) << 20) - 1);
        const uint8_t* p = reinterpret_cast<const uint8_t*>(page);
        EXPECT_TRUE(std::all_of(p, p + (size_t(2) << 20), [](uint8_t v) { return v == 0; })) << "not released";
      }
    }
}
