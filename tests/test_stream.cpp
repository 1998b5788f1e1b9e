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

// Issue 28 item 5: showing and hiding channels of a streamed file of three through the same engine
// (VolumeStream::set_channels, what the viewer's channel list calls): a channel shown is streamed
// in, a hidden one's pages go, and each set draws what a fresh engine for it draws, bit for bit.
TEST_F(Stream, ShowingAChannelStreamsItInWithoutANewEngine) {
  TempDir dir;
  std::vector<std::string> raws;
  for (uint32_t c = 0; c < 3; ++c) {  // three different fields on one 128 x 64 x 70 grid
    DenseVolume v;
    v.info.dims = {128, 64, 70};
    v.data.resize(v.info.byte_size());
    for (size_t i = 0; i < v.data.size(); ++i) {
      const size_t x = i % 128, y = i / 128 % 64, z = i / (128 * 64);
      v.data[i] = uint8_t(c == 0 ? x * 2 : c == 1 ? (y * 4) ^ z : (x + y + z) % 200);
    }
    raws.push_back(dir.file("c" + std::to_string(c) + "_128x64x70_uint8.raw"));
    std::ofstream(raws.back(), std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  }
  const std::string path = dir.file("three.scv");
  convert_channels_to_scv({.count = 3, .open = [&](uint32_t c) { return open_raw_source(raws[c], {}); }}, path, {});
  const ScvReader reader(path);
  ASSERT_EQ(reader.channel_count(), 3u);
  const auto& h = reader.header();
  const ValueMapping mapping = make_value_mapping(h.type, h.value_min, h.value_max, shader::kLutSize);
  auto tables = [&](const std::vector<uint32_t>& channels) {
    std::vector<float> lut;
    for (uint32_t c : channels) {
      const std::vector<float> t = build_lut(TransferFunction::ramp(60.0 + 30.0 * c, 255.0), mapping, shader::kLutSize);
      lut.insert(lut.end(), t.begin(), t.end());
    }
    return lut;
  };
  RenderSettings s = settings(48, 40);
  s.ess = EssMode::Chebyshev;
  s.blend = BlendMode::Mip;
  StreamRequest request;
  request.budget_bytes = 8u << 20;
  request.image_limit = 2ull << 30;
  request.max_image_dimension = shared_context().properties().limits.maxImageDimension3D;
  request.max_images = shader::kMaxVolumeImages;
  request.mapping = mapping;
  request.camera = default_view(Vec3{128, 64, 70});
  request.width = s.width;
  request.height = s.height;
  auto fresh = [&](const std::vector<uint32_t>& channels) {  // a new engine for the set
    VolumeRenderer renderer(shared_context());
    StreamRequest r = request;
    r.channels = channels;
    VolumeStream stream(renderer, reader, r, tables(channels));
    stream.finish();
    return renderer.render(stream.rays(), s).pixels;
  };
  auto pages_of = [](const VolumeStream& stream, size_t k) {  // drawn channel k's resident bricks
    const LevelResidency& lv = stream.volume().drawn();
    const size_t n = lv.bricks.brick_count();
    return std::count(lv.resident.begin() + k * n, lv.resident.begin() + (k + 1) * n, uint8_t(1));
  };

  VolumeRenderer renderer(shared_context());
  request.channels = {0, 2};
  VolumeStream stream(renderer, reader, request, tables({0, 2}));
  stream.finish();
  const auto two = renderer.render(stream.rays(), s).pixels;
  EXPECT_EQ(two, fresh({0, 2}));
  EXPECT_EQ(stream.volume().drawn().resident.size(), 2 * stream.volume().drawn().bricks.brick_count())
      << "the hidden channel has no brick slots";
  const uint64_t uploads = stream.fresh_uploads();

  stream.set_channels({0, 1, 2}, tables({0, 1, 2}), mapping);  // channel 1 shown
  EXPECT_GT(stream.progress().bricks_pending, 0u) << "the channel shown streams in";
  stream.finish();
  EXPECT_EQ(stream.fresh_uploads(), uploads + 1);
  EXPECT_GT(pages_of(stream, 1), 0);
  const auto three = renderer.render(stream.rays(), s).pixels;
  EXPECT_NE(three, two);
  EXPECT_EQ(three, fresh({0, 1, 2})) << "the set shown later draws what an engine started with it draws";

  stream.set_channels({0, 2}, tables({0, 2}), mapping);  // hidden again: its pages go
  stream.finish();
  EXPECT_EQ(stream.volume().channels(), (std::vector<uint32_t>{0, 2}));
  EXPECT_EQ(renderer.render(stream.rays(), s).pixels, two);
}
