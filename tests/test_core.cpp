#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "util/atomic_file.hpp"
#include "maps/block_grid.hpp"
#include "core/camera.hpp"
#include "util/error.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/synth.hpp"
#include "core/transfer_function.hpp"
#include "shared_types.h"
#include "test_helpers.hpp"

using namespace sparsecast;

TEST(Dims, ParsesAndRejects) {
  EXPECT_EQ(parse_dims("256x128x7"), (Dims{256, 128, 7}));
  for (const char* bad : {"", "256x128", "0x1x1", "1x1x1x1", "axbxc", "1x-1x1", "1x1x1 "})
    EXPECT_THROW(parse_dims(bad), Error) << bad;
}

TEST(VoxelType, TexelMappingRoundTrips) {
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32})
    for (double raw : {0.0, 1.0, 200.0})
      EXPECT_NEAR(raw_from_texel(type, texel_value(type, raw)), raw, 1e-9);
  EXPECT_DOUBLE_EQ(texel_value(VoxelType::Int16, -32768), 0.0);
  EXPECT_DOUBLE_EQ(texel_value(VoxelType::Int16, 32767), 1.0);
  EXPECT_THROW(parse_voxel_type("int32"), Error);
}

TEST(TransferFunction, LinearBetweenPointsClampedOutside) {
  const auto tf = TransferFunction::from_json_text(
      R"({"points": [[10, 1, 0, 0, 0], [20, 0, 1, 0, 1]]})", "test");
  EXPECT_EQ(tf.evaluate(0)[3], 0.0);
  EXPECT_EQ(tf.evaluate(100)[3], 1.0);
  EXPECT_DOUBLE_EQ(tf.evaluate(15)[0], 0.5);
  EXPECT_DOUBLE_EQ(tf.evaluate(15)[3], 0.5);
}

TEST(TransferFunction, SortsPointsAndHandlesDuplicatesAsSteps) {
  const auto tf = TransferFunction::from_json_text(
      R"({"points": [[20, 1, 1, 1, 1], [10, 0, 0, 0, 0], [10, 0, 0, 0, 0.5]]})", "test");
  EXPECT_DOUBLE_EQ(tf.evaluate(9.999)[3], 0.0);
  EXPECT_DOUBLE_EQ(tf.evaluate(10)[3], 0.5);  // right-continuous at a duplicate position
  EXPECT_DOUBLE_EQ(tf.evaluate(15)[3], 0.75);
}

TEST(TransferFunction, SinglePointIsConstant) {
  const auto tf = TransferFunction::from_json_text(R"({"points": [[5, 0.2, 0.3, 0.4, 0.5]]})", "t");
  EXPECT_DOUBLE_EQ(tf.evaluate(-1e9)[3], 0.5);
  EXPECT_DOUBLE_EQ(tf.evaluate(1e9)[1], 0.3);
}

TEST(TransferFunction, RejectsBadFiles) {
  for (const char* bad : {"", "{", "[]", R"({"points": []})", R"({"points": [[1, 2, 3]]})",
                          R"({"points": [[1, 0, 0, 0, 1.5]]})", R"({"points": [[1, 0, 0, "a", 1]]})",
                          R"({"pts": [[1, 0, 0, 0, 1]]})"})
    EXPECT_THROW(TransferFunction::from_json_text(bad, "test"), Error) << bad;
  EXPECT_THROW(TransferFunction::from_file("/nonexistent/tf.json"), Error);
}

TEST(TransferFunction, RampOption) {
  const auto tf = TransferFunction::parse_option("ramp:10:30");
  EXPECT_DOUBLE_EQ(tf.evaluate(5)[3], 0.0);
  EXPECT_DOUBLE_EQ(tf.evaluate(20)[3], 0.5);
  EXPECT_DOUBLE_EQ(tf.evaluate(40)[3], 1.0);
  EXPECT_DOUBLE_EQ(tf.evaluate(20)[0], 1.0);
  for (const char* bad : {"ramp:", "ramp:1", "ramp:3:1", "ramp:a:b", "ramp:1:2x", "ramp:nan:3"})
    EXPECT_THROW(TransferFunction::parse_option(bad), Error) << bad;
}

TEST(TransferFunction, LutMatchesFunctionAtEntries) {
  const auto tf = TransferFunction::ramp(50, 150);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  const auto lut = build_lut(tf, mapping, shader::kLutSize);
  ASSERT_EQ(lut.size(), 4u * shader::kLutSize);
  // The texel of raw value 100 maps to the entry whose data value is 100.
  const double index = texel_value(VoxelType::UInt8, 100) * mapping.scale + mapping.offset;
  EXPECT_NEAR(index, 100.0 / 255.0 * (shader::kLutSize - 1), 1e-9);
  EXPECT_FLOAT_EQ(lut[4 * (shader::kLutSize - 1) + 3], 1.0f);
  EXPECT_FLOAT_EQ(lut[3], 0.0f);
}

TEST(Camera, AxisViewFitsExtentAndLooksAlongAxis) {
  const Vec3 extent{200, 100, 50};
  const Camera cam = axis_view("+z", extent, 400, 400);
  EXPECT_TRUE(cam.ortho);
  EXPECT_DOUBLE_EQ(cam.ortho_height, 200.0);  // width 200 across a square image
  const ViewRays rays = make_view_rays(cam, {1, 1, 1}, 400, 400);
  EXPECT_NEAR(rays.forward.z, 1.0, 1e-12);
  EXPECT_NEAR(rays.forward.x, 0.0, 1e-12);
  // Right edge of the image is x = extent.x, top edge y = 0 (image-up is -y for z views).
  EXPECT_NEAR((rays.eye + rays.right).x, 200.0, 1e-9);
  EXPECT_NEAR((rays.eye + rays.up).y, 50.0 - 100.0, 1e-9);
  const Camera side = axis_view("-x", extent, 300, 100);
  EXPECT_DOUBLE_EQ(side.ortho_height, std::fmax(50.0, 100.0 / 3.0));
  EXPECT_THROW(axis_view("z", extent, 10, 10), Error);
}

TEST(Camera, PerspectiveBasisAndValidation) {
  Camera cam;
  cam.eye = {0, 0, -10};
  cam.at = {0, 0, 0};
  cam.up = {0, 1, 0};
  cam.fov_deg = 90;
  const ViewRays rays = make_view_rays(cam, {1, 1, 1}, 200, 100);
  EXPECT_NEAR(length(rays.up), 1.0, 1e-12);     // tan(45 deg)
  EXPECT_NEAR(length(rays.right), 2.0, 1e-12);  // times the aspect ratio
  EXPECT_NEAR(dot(rays.right, rays.forward), 0.0, 1e-12);
  Camera bad = cam;
  bad.up = {0, 0, 1};
  EXPECT_THROW(make_view_rays(bad, {1, 1, 1}, 10, 10), Error);  // up parallel to view
  bad = cam;
  bad.fov_deg = 180;
  EXPECT_THROW(make_view_rays(bad, {1, 1, 1}, 10, 10), Error);
  bad = cam;
  bad.eye = {NAN, 0, 0};
  EXPECT_THROW(make_view_rays(bad, {1, 1, 1}, 10, 10), Error);
  bad = cam;
  bad.eye = {0, 0, -1e300};
  EXPECT_THROW(make_view_rays(bad, {1, 1, 1}, 10, 10), Error);
  EXPECT_THROW(make_view_rays(cam, {1, 1, 1}, 0, 10), Error);
}

TEST(Camera, SpacingScalesIntoTexelSpace) {
  Camera cam = axis_view("+z", {100, 100, 200}, 10, 10);
  const ViewRays rays = make_view_rays(cam, {1, 1, 2}, 10, 10);
  EXPECT_NEAR(rays.eye.z, -100.0 / 2.0, 1e-9);  // world z = -100 is texel z = -50
  EXPECT_NEAR(rays.eye.x, 50.0, 1e-9);
}

TEST(Png, WritesAndReadsBack) {
  test_support::TempDir dir;
  ImageRGBA image(3, 2);
  image.at(0, 0)[0] = 1.0f;
  image.at(2, 1)[1] = 0.5f;
  image.at(1, 1)[2] = 2.0f;  // clamped
  const std::string path = dir.file("x.png");
  write_png(image, path);
  unsigned w = 0, h = 0;
  const auto px = read_png_rgba8(path, w, h);
  ASSERT_EQ(w, 3u);
  ASSERT_EQ(h, 2u);
  EXPECT_EQ(px[0], 255);
  EXPECT_EQ(px[(1 * 3 + 2) * 4 + 1], 128);
  EXPECT_EQ(px[(1 * 3 + 1) * 4 + 2], 255);
  EXPECT_EQ(px[3], 255);  // opaque: composited over black
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp-" + std::to_string(::getpid())));
  EXPECT_THROW(write_png(image, dir.file("missing-dir/x.png")), Error);
}

TEST(AtomicFile, LeavesNothingWithoutCommit) {
  test_support::TempDir dir;
  const std::string path = dir.file("out.bin");
  {
    AtomicFile f(path);
    f.write("abc", 3);
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
  {
    AtomicFile f(path);
    f.write("abc", 3);
    f.commit();
  }
  EXPECT_EQ(std::filesystem::file_size(path), 3u);
}

TEST(Synth, DeterministicBySeedAndStreamsIdentically) {
  SynthOptions o;
  o.shape = SynthShape::Blobs;
  o.dims = {37, 29, 23};
  o.type = VoxelType::UInt16;
  o.occupancy = 0.2;
  const DenseVolume a = synth_volume(o), b = synth_volume(o);
  EXPECT_EQ(a.data, b.data);
  o.seed = 2;
  EXPECT_NE(synth_volume(o).data, a.data);
  o.seed = 1;
  test_support::TempDir dir;
  synth_to_raw(o, dir.file("v.raw"));
  std::ifstream in(dir.file("v.raw"), std::ios::binary);
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), {});
  EXPECT_EQ(bytes, a.data);
}

TEST(Synth, BlobsHitTheRequestedOccupancy) {
  SynthOptions o;
  o.shape = SynthShape::Blobs;
  o.dims = {96, 96, 96};
  for (double occupancy : {0.05, 0.4}) {
    o.occupancy = occupancy;
    const DenseVolume v = synth_volume(o);
    size_t nonzero = 0;
    for (uint8_t x : v.data) nonzero += x != 0;
    EXPECT_NEAR(double(nonzero) / v.data.size(), occupancy, 0.35 * occupancy) << occupancy;
  }
}

TEST(Image, CompareImagesCountsNaNAsTheLargestDifference) {
  sparsecast::ImageRGBA a(2, 1), b(2, 1);
  a.pixels[0] = 0.5f;
  b.pixels[0] = 0.5f;
  EXPECT_EQ(sparsecast::compare_images(a, b).rmse, 0.0);
  a.pixels[4] = std::nanf("");
  const auto e = sparsecast::compare_images(a, b);
  EXPECT_EQ(e.max_abs, 1.0);
  EXPECT_EQ(e.share_over_1_255, 0.5);
  EXPECT_GT(e.rmse, 0.4);
  EXPECT_TRUE(std::isfinite(e.psnr_db));
}

// compute_block_ranges reduces separably (x, then y, then z); the ranges must equal a direct loop
// over each block and its apron, for every type, block size, and dimensions B does not divide.
TEST(BlockGrid, SeparableBlockRangesEqualTheDirectLoops) {
  const sparsecast::VoxelType types[] = {sparsecast::VoxelType::UInt8, sparsecast::VoxelType::UInt16,
                                         sparsecast::VoxelType::Int16, sparsecast::VoxelType::Float32};
  int trial = 0;
  for (const auto type : types)
    for (unsigned b : {1u, 2u, 4u, 8u, 16u}) {
      const Dims dims{uint32_t(13 + 7 * trial % 23), uint32_t(9 + 5 * trial % 17), uint32_t(5 + 3 * trial % 11)};
      const DenseVolume v = test_support::synth(trial % 2 ? SynthShape::Noise : SynthShape::Blobs, dims, type, 0.2, 40 + trial);
      const auto [lo, hi] = value_range(v);
      const ValueMapping mapping = make_value_mapping(type, lo, hi, shader::kLutSize);
      const BlockGrid grid = make_block_grid(dims, b);
      const std::vector<uint32_t> ranges = compute_block_ranges(v, grid, mapping);
      ASSERT_EQ(ranges.size(), grid.block_count());
      size_t i = 0, differing = 0;
      for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
        for (uint32_t by = 0; by < grid.map[1]; ++by)
          for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
            const auto [a, c] = test_support::block_apron_range(v, grid, bx, by, bz);
            differing += ranges[i] != pack_block_range(a, c, mapping);
          }
      EXPECT_EQ(differing, 0u) << voxel_type_name(type) << " B = " << b << " dims " << format_dims(dims);
      ++trial;
    }
}

TEST(BlockGrid, AutoBlockSizeIsFineOnlyOnCpuDevicesWithSkippingAndSmallMaps) {
  EXPECT_EQ(auto_dense_block_size({256, 256, 199}, true, true), 1u);
  EXPECT_EQ(auto_dense_block_size({512, 512, 328}, true, true), 2u);  // 86 M voxels: 10.7 M blocks at B = 2
  EXPECT_EQ(auto_dense_block_size({1024, 1024, 796}, true, true), 4u);
  EXPECT_EQ(auto_dense_block_size({64, 64, 1000}, true, true), 2u);  // 8 x 1000 octant planes > 4096
  EXPECT_EQ(auto_dense_block_size({64, 64, 5000}, true, true), 4u);
  EXPECT_EQ(auto_dense_block_size({256, 256, 199}, false, true), 4u);  // GPUs
  EXPECT_EQ(auto_dense_block_size({256, 256, 199}, true, false), 4u);  // --ess none never reads a map
  EXPECT_EQ(auto_ess_mode(true, false), EssMode::Anisotropic);
  EXPECT_EQ(auto_ess_mode(true, true), EssMode::Chebyshev);
  EXPECT_EQ(auto_ess_mode(false, false), EssMode::Chebyshev);
  EXPECT_THROW(make_block_grid({8, 8, 8}, 3), Error);
}
