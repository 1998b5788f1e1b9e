// The streaming engine driven through its API, as a viewer drives it: table changes while bricks
// stream. Whatever the worker's timing, every frame is complete (no occupied block drawn by no
// level), and a new table is drawn only once its stand-in is resident; until then the old one.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <fstream>

#include "convert/brick_converter.hpp"
#include "core/camera.hpp"
#include "gpu_test_support.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "stream/volume_stream.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class Stream : public GpuTest {
 protected:
  void SetUp() override {
    if (!shared_context().has_sparse()) GTEST_SKIP() << "the Vulkan device has no sparse 3D residency";
  }
};

}  // namespace

TEST_F(Stream, ANewTableIsDrawnOnlyOnceItsStandInIsResidentAndEveryFrameIsComplete) {
  TempDir dir;
  // Values rise along x: a ramp from `lo` makes the part beyond x = lo * width visible, so every
  // table change moves the stand-in's bricks (level 1 here: four bricks along x).
  DenseVolume v;
  v.info.dims = {512, 64, 64};
  v.data.resize(v.info.byte_size());
  for (size_t i = 0; i < v.data.size(); ++i) v.data[i] = uint8_t(1 + (i % 512) * 254 / 511);
  const std::string raw = dir.file("v_512x64x64_uint8.raw"), path = dir.file("v.scv");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  convert_to_scv(*open_raw_source(raw, {}), path, {});
  const ScvReader reader(path);
  const auto& h = reader.header();
  const ValueMapping mapping = make_value_mapping(h.type, h.value_min, h.value_max, shader::kLutSize);
  auto table = [&](double lo) {
    return build_lut(TransferFunction::ramp(h.value_min + lo * (h.value_max - h.value_min), h.value_max), mapping,
                     shader::kLutSize);
  };

  VolumeRenderer renderer(shared_context());
  const RenderSettings s = [] {
    RenderSettings r = settings(48, 48);
    r.ess = EssMode::Chebyshev;
    return r;
  }();
  StreamRequest request;
  request.budget_bytes = 2u << 20;  // of 32 level-0 pages, with maps and backlog
  request.image_limit = 2ull << 30;
  request.max_image_dimension = shared_context().properties().limits.maxImageDimension3D;
  request.max_images = shader::kMaxVolumeImages;
  request.mapping = mapping;
  request.camera = default_view(v.info.extent());
  request.width = s.width;
  request.height = s.height;
  std::vector<float> drawn = table(0.6);
  VolumeStream stream(renderer, reader, request, drawn);
  ASSERT_TRUE(stream.plan().stand_in) << stream.plan().note;
  std::printf("[ stream ] %s\n", stream.plan().note.c_str());
  stream.finish();

  unsigned pending_frames = 0, uncovered_frames = 0, switches = 0;
  for (double lo : {0.2, 0.7, 0.45, 0.1, 0.8, 0.3}) {
    SCOPED_TRACE("ramp from " + std::to_string(lo));
    std::vector<float> next = table(lo);
    stream.set_transfer_function(next);
    for (int k = 0; k < 1000; ++k) {  // pump as frames would, until everything planned is resident
      stream.pump(8.0);
      const StreamProgress p = stream.progress();
      ASSERT_EQ(p.bricks_failed, 0u);
      EXPECT_EQ(p.blocks_uncovered, 0u) << "a frame would leave occupied blocks out";
      uncovered_frames += p.blocks_uncovered != 0;
      if (p.table_pending) {
        ++pending_frames;
        EXPECT_EQ(stream.lut(), drawn) << "while the new table's stand-in streams in, the old one is drawn";
      } else {
        EXPECT_EQ(stream.lut(), next);
      }
      (void)renderer.render(stream.rays(), s);
      if (!p.table_pending && p.complete()) break;
      stream.wait_ready(1, 50.0);
    }
    EXPECT_FALSE(stream.progress().table_pending);
    EXPECT_TRUE(stream.progress().complete());
    // The old table's held bricks go at the next pump: holds do not pile up over table changes.
    stream.pump(8.0);
    const std::vector<uint8_t>& own = stream.plan().stand_in_own;
    EXPECT_EQ(stream.progress().stand_in_bricks, uint64_t(std::count(own.begin(), own.end(), uint8_t(1))));
    switches += stream.lut() == next;
    drawn = std::move(next);
  }
  EXPECT_EQ(switches, 6u);
  std::printf("[ stream ] 6 table changes: %u frames drawn with the previous table while its successor's stand-in "
              "streamed in; %u frames with blocks left out\n", pending_frames, uncovered_frames);
}
