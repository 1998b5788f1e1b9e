// The converter's waves of bands (level_builder.hpp, for large slices): the same .scv byte for
// byte as a slab at a time, and the summary chunks compressed as they are written (ChunkStream)
// into the same zstd frames as compressed whole.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "convert/brick_converter.hpp"
#include "convert/chunk_stream.hpp"
#include "convert/convert_workspace.hpp"
#include "core/synth.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using convert_detail::Bytes;
using convert_detail::ChunkStream;
using convert_detail::SlabBuffer;
using convert_detail::Workspace;

namespace {

// A source that cannot read rows: the converter takes its read_slices path (double-buffered slabs).
class SlicesOnly : public SlabSource {
 public:
  explicit SlicesOnly(std::unique_ptr<SlabSource> inner) : inner_(std::move(inner)) {}
  const VolumeInfo& info() const override { return inner_->info(); }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override { inner_->read_slices(z, count, dst); }
  std::string description() const override { return inner_->description(); }

 private:
  std::unique_ptr<SlabSource> inner_;
};

// The file's bytes with the metadata's "created" time blanked (two runs differ there only).
std::vector<uint8_t> bytes_but_created(const std::string& path) {
  std::vector<uint8_t> b = test_support::slurp_bytes(path);
  const std::string key = "\"created\":\"";
  const auto at = std::search(b.begin(), b.end(), key.begin(), key.end());
  EXPECT_NE(at, b.end()) << path;
  if (at != b.end()) std::fill(at + long(key.size()), std::find(at + long(key.size()), b.end(), '"'), 'x');
  return b;
}

}  // namespace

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

// Waves of 1, 2 and 3 bands, every next level's slab released behind them and every level's
// chunks streamed (bounds 0), against the defaults (a slab at a time at these sizes): the same
// file but for the created time. Several slabs and bands, odd dims, a single slice, both input
// paths, the max pyramid, non-finite floats; the 4100^2 slice is large enough that whole 2 MiB
// pages of its next level's slab and of its chunks are released while they are in use.
TEST(ConvertBands, WavesWriteTheSameFileAsWholeSlabs) {
  test_support::TempDir dir;
  struct Case {
    Dims dims;
    VoxelType type;
    scv::PyramidReduction pyramid;
  };
  const Case cases[] = {{{70, 45, 71}, VoxelType::UInt8, scv::PyramidReduction::Mean},
                        {{150, 133, 40}, VoxelType::UInt16, scv::PyramidReduction::Mean},
                        {{70, 99, 37}, VoxelType::Float32, scv::PyramidReduction::Mean},
                        {{131, 97, 33}, VoxelType::Int16, scv::PyramidReduction::Max},
                        {{300, 250, 1}, VoxelType::UInt8, scv::PyramidReduction::Max},
                        {{4100, 4100, 1}, VoxelType::UInt8, scv::PyramidReduction::Mean}};
  for (const Case& c : cases) {
    DenseVolume v;
    if (c.dims[0] < 1000) {
      v = test_support::synth(SynthShape::Blobs, c.dims, c.type, 0.3);
    } else {  // blobs would take seconds here: a pattern, with empty (uniform) bricks at the right
      v.info.dims = c.dims;
      v.info.type = c.type;
      v.data.resize(size_t(c.dims[0]) * c.dims[1]);
      for (size_t i = 0; i < v.data.size(); ++i) {
        const size_t x = i % c.dims[0], y = i / c.dims[0];
        v.data[i] = x > 3000 ? 0 : uint8_t((x * 7 + y * 13 + (x * y) / 97) % 251);
      }
    }
    if (c.type == VoxelType::Float32) {
      store_voxel(v, (31 * size_t(c.dims[1]) + 40) * c.dims[0] + 5, NAN);
      store_voxel(v, (32 * size_t(c.dims[1]) + 64) * c.dims[0] + 69, INFINITY);
    }
    const std::string raw = dir.file("v_" + format_dims(c.dims) + "_" + std::string(voxel_type_name(c.type)) + ".raw");
    test_support::write_bytes(raw, v.data);
    SCOPED_TRACE(format_dims(c.dims) + " " + std::string(voxel_type_name(c.type)));
    ConvertOptions options;
    options.pyramid = c.pyramid;
    options.replace_output = true;  // the waves' files are written again for every case
    const std::string want_path = dir.file("whole_" + format_dims(c.dims) + ".scv");
    auto source = open_raw_source(raw, {});
    convert_to_scv(*source, want_path, options);
    const std::vector<uint8_t> want = bytes_but_created(want_path);
    for (const uint32_t wave : {1u, 2u, 3u})
      for (const bool rows : {true, false}) {
        if (c.dims[0] > 1000 && wave != 2) continue;  // one run of the large slice is enough
        options.banding = {.window_bytes = 0, .stream_bytes = 0, .wave_bands = wave};
        const std::string path = dir.file("waves" + std::to_string(wave) + (rows ? "r" : "s") + ".scv");
        std::unique_ptr<SlabSource> in = open_raw_source(raw, {});
        if (!rows) in = std::make_unique<SlicesOnly>(std::move(in));
        convert_to_scv(*in, path, options);
        EXPECT_TRUE(bytes_but_created(path) == want) << "waves of " << wave << (rows ? ", rows" : ", slices");
      }
  }
}
