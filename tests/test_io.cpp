#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "util/error.hpp"
#include "io/raw_volume.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

namespace {
void write_bytes(const std::string& path, const void* data, size_t n) {
  std::ofstream out(path, std::ios::binary);
  out.write(static_cast<const char*>(data), std::streamsize(n));
}
}  // namespace

TEST(RawName, ParsesDimsAndTypeAnywhereInTheName) {
  auto a = parse_raw_name("/data/osv_kingsnake_256x256x199_uint8_from_zfp.raw");
  ASSERT_TRUE(a);
  EXPECT_EQ(a->dims, (Dims{256, 256, 199}));
  EXPECT_EQ(a->type, VoxelType::UInt8);
  auto b = parse_raw_name("imageio_stent_ct_128x128x256_int16.raw");
  ASSERT_TRUE(b);
  EXPECT_EQ(b->type, VoxelType::Int16);
  EXPECT_FALSE(parse_raw_name("volume.raw"));
  EXPECT_FALSE(parse_raw_name("v_0x4x4_uint8.raw"));
}

TEST(RawVolume, ReadsWithExplicitDims) {
  test_support::TempDir dir;
  const uint16_t voxels[6] = {1, 2, 3, 4, 5, 65535};
  write_bytes(dir.file("plain.raw"), voxels, sizeof voxels);
  RawReadOptions o;
  o.dims = Dims{3, 2, 1};
  o.type = VoxelType::UInt16;
  const DenseVolume v = read_raw_volume(dir.file("plain.raw"), o);
  EXPECT_EQ(v.raw(2, 1, 0), 65535.0);
  EXPECT_EQ(v.raw(1, 0, 0), 2.0);
  const auto [lo, hi] = value_range(v);
  EXPECT_EQ(lo, 1.0);
  EXPECT_EQ(hi, 65535.0);
}

TEST(RawVolume, WrongSizeSaysWhatItExpected) {
  test_support::TempDir dir;
  const uint8_t voxels[10] = {};
  write_bytes(dir.file("v_4x4x4_uint8.raw"), voxels, sizeof voxels);
  try {
    read_raw_volume(dir.file("v_4x4x4_uint8.raw"), {});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("is 10 bytes but 4x4x4 uint8 needs 64 bytes"),
              std::string::npos)
        << e.what();
  }
}

TEST(RawVolume, MissingDimsOrFileIsAnError) {
  test_support::TempDir dir;
  const uint8_t voxels[8] = {};
  write_bytes(dir.file("noname.raw"), voxels, sizeof voxels);
  EXPECT_THROW(read_raw_volume(dir.file("noname.raw"), {}), Error);
  EXPECT_THROW(read_raw_volume(dir.file("absent_2x2x2_uint8.raw"), {}), Error);
  EXPECT_THROW(read_raw_volume(dir.path().string(), {}), Error);  // a directory
}

TEST(RawVolume, NonFiniteFloatsFollowTheDocumentedRule) {
  test_support::TempDir dir;
  const float voxels[5] = {NAN, 2.0f, INFINITY, -INFINITY, -3.0f};
  write_bytes(dir.file("f_5x1x1_float32.raw"), voxels, sizeof voxels);
  size_t replaced = 0;
  const DenseVolume v = read_raw_volume(dir.file("f_5x1x1_float32.raw"), {}, &replaced);
  EXPECT_EQ(replaced, 3u);
  EXPECT_EQ(v.raw(0, 0, 0), -3.0);  // NaN -> finite minimum
  EXPECT_EQ(v.raw(2, 0, 0), 2.0);   // +Inf -> finite maximum
  EXPECT_EQ(v.raw(3, 0, 0), -3.0);  // -Inf -> finite minimum
}

TEST(RawVolume, ReadsSharedDataWhenPresent) {
  const std::string path =
      std::string(SPARSECAST_SOURCE_DIR) + "/../shared/data/osv_fuel/osv_fuel_64x64x64_uint8_from_zfp.raw";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "shared data not found at " << path;
  const DenseVolume v = read_raw_volume(path, {});
  EXPECT_EQ(v.info.dims, (Dims{64, 64, 64}));
  const auto [lo, hi] = value_range(v);
  EXPECT_LT(lo, hi);
}
