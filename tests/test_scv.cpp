// The brick file: round trips, pyramid, summaries, and every way a file can be bad.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>

#include "convert/brick_converter.hpp"
#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "core/synth.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

using test_support::slurp_bytes;
using test_support::write_bytes;

namespace {

// Writes a raw file named with its dims and type, converts it, returns the .scv path.
std::string convert_volume(const test_support::TempDir& dir, const DenseVolume& v, const std::string& stem,
                           const ConvertOptions& options = {}) {
  const std::string raw = dir.file(stem + "_" + format_dims(v.info.dims) + "_" +
                                   std::string(voxel_type_name(v.info.type)) + ".raw");
  write_bytes(raw, v.data);
  const std::string scv_path = dir.file(stem + ".scv");
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, scv_path, options);
  return scv_path;
}

// The next pyramid level as formats/scv.md defines it, independent of the converter.
DenseVolume reference_downsample(const DenseVolume& v) { return downsample_2x(v); }

// (min, max) over [first, last] boxes; any non-finite voxel gives (-inf, +inf).
std::pair<double, double> box_range(const DenseVolume& v, const uint32_t first[3], const uint32_t last[3]) {
  double lo = INFINITY, hi = -INFINITY;
  bool non_finite = false;
  for (uint32_t z = first[2]; z <= last[2]; ++z)
    for (uint32_t y = first[1]; y <= last[1]; ++y)
      for (uint32_t x = first[0]; x <= last[0]; ++x) {
        const double value = v.raw(x, y, z);
        if (!std::isfinite(value)) non_finite = true;
        else lo = std::min(lo, value), hi = std::max(hi, value);
      }
  if (non_finite) return {-INFINITY, INFINITY};
  return {lo, hi};
}

void expect_same_voxels(const DenseVolume& got, const DenseVolume& want, const std::string& what) {
  ASSERT_EQ(got.info.dims, want.info.dims) << what;
  const size_t n = want.info.voxel_count();
  size_t bad = 0;
  for (size_t i = 0; i < n && bad < 5; ++i) {
    const uint32_t x = uint32_t(i % want.info.dims[0]), y = uint32_t(i / want.info.dims[0] % want.info.dims[1]),
                   z = uint32_t(i / (size_t(want.info.dims[0]) * want.info.dims[1]));
    const double a = got.raw(x, y, z), b = want.raw(x, y, z);
    if (!(a == b || (std::isnan(a) && std::isnan(b)))) {
      ADD_FAILURE() << what << " voxel (" << x << ", " << y << ", " << z << "): " << a << " != " << b;
      ++bad;
    }
  }
}

// Checks every level's voxels, block summaries and brick ranges of `path` against `v` and an
// independent pyramid.
void expect_file_matches(const std::string& path, const DenseVolume& v) {
  const ScvReader reader(path);
  DenseVolume want = v;
  for (uint32_t l = 0; l < reader.levels().size(); ++l, want = reference_downsample(want)) {
    const std::string what = std::string(voxel_type_name(v.info.type)) + " level " + std::to_string(l);
    expect_same_voxels(reader.read_level(l), want, what);
    const BlockGrid grid = make_block_grid(want.info.dims, 4);
    const auto summaries = reader.read_block_summaries(l);
    ASSERT_EQ(summaries.size(), grid.block_count()) << what;
    size_t i = 0, wrong = 0;
    for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
      for (uint32_t by = 0; by < grid.map[1]; ++by)
        for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
          uint32_t first[3], last[3];
          const uint32_t b[3] = {bx, by, bz};
          for (int a = 0; a < 3; ++a) grid.apron_range(a, b[a], first[a], last[a]);
          const auto expected = box_range(want, first, last);
          if (summaries[i] != expected && wrong++ < 5)
            ADD_FAILURE() << what << " block (" << bx << ", " << by << ", " << bz << "): (" << summaries[i].first
                          << ", " << summaries[i].second << ") != (" << expected.first << ", " << expected.second << ")";
        }
    const scv::Level& lv = reader.levels()[l];
    const Dims S = reader.header().brick;
    i = 0;
    for (uint32_t bz = 0; bz < lv.bricks[2]; ++bz)
      for (uint32_t by = 0; by < lv.bricks[1]; ++by)
        for (uint32_t bx = 0; bx < lv.bricks[0]; ++bx, ++i) {
          const uint32_t b[3] = {bx, by, bz};
          uint32_t first[3], last[3];
          for (int a = 0; a < 3; ++a) first[a] = b[a] * S[a], last[a] = std::min(first[a] + S[a], lv.dims[a]) - 1;
          const auto expected = box_range(want, first, last);
          const auto& e = reader.bricks(l)[i];
          EXPECT_EQ(std::make_pair(e.min, e.max), expected) << what << " brick " << i;
        }
  }
}

// A source that cannot read rows, so that the converter takes its read_slices path (as for
// gzip NRRD, TIFF and OpenVDB inputs).
class ReadOnlySource : public SlabSource {
 public:
  explicit ReadOnlySource(std::unique_ptr<SlabSource> inner) : inner_(std::move(inner)) {}
  const VolumeInfo& info() const override { return inner_->info(); }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override { inner_->read_slices(z, count, dst); }
  std::string description() const override { return inner_->description(); }

 private:
  std::unique_ptr<SlabSource> inner_;
};

}  // namespace

TEST(Scv, RoundTripsEveryVoxelTypeOnOddDims) {
  test_support::TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    const DenseVolume v = test_support::synth(SynthShape::Blobs, {67, 45, 37}, type, 0.2);
    const std::string path = convert_volume(dir, v, "v" + std::to_string(int(type)));
    const ScvReader reader(path);
    EXPECT_EQ(reader.header().dims, v.info.dims);
    EXPECT_EQ(reader.header().brick, scv::brick_shape_for(type));
    const DenseVolume back = reader.read_level(0);
    EXPECT_EQ(back.data, v.data) << voxel_type_name(type);
    const auto [lo, hi] = value_range(v);
    EXPECT_EQ(reader.header().value_min, lo);
    EXPECT_EQ(reader.header().value_max, hi);
  }
}

TEST(Scv, PyramidLevelsAreTwoByTwoMeans) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Noise, {133, 70, 41}, VoxelType::UInt8);
  const ScvReader reader(convert_volume(dir, v, "p"));
  ASSERT_EQ(reader.levels().size(), scv::level_count_for(v.info.dims, {64, 32, 32}));
  ASSERT_GE(reader.levels().size(), 3u);
  const DenseVolume l1 = reader.read_level(1);
  EXPECT_EQ(l1.info.dims, (Dims{67, 35, 21}));
  EXPECT_EQ(l1.info.spacing.x, 2.0);
  for (auto [i, j, k] : {std::array<uint32_t, 3>{0, 0, 0}, {10, 7, 3}, {66, 34, 20}, {33, 0, 20}}) {
    double sum = 0;
    for (uint32_t dz = 0; dz < 2; ++dz)
      for (uint32_t dy = 0; dy < 2; ++dy)
        for (uint32_t dx = 0; dx < 2; ++dx)
          sum += v.raw(std::min(2 * i + dx, 132u), std::min(2 * j + dy, 69u), std::min(2 * k + dz, 40u));
    EXPECT_EQ(l1.raw(i, j, k), std::lround(sum / 8)) << i << "," << j << "," << k;
  }
  const auto& last = reader.levels().back();
  EXPECT_LE(last.dims[0], 64u);
  EXPECT_LE(last.dims[1], 32u);
  EXPECT_LE(last.dims[2], 32u);
}

TEST(Scv, BlockSummariesCoverBlockPlusApron) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Blobs, {70, 37, 45}, VoxelType::Int16, 0.1);
  const ScvReader reader(convert_volume(dir, v, "s"));
  const auto summaries = reader.read_block_summaries(0);
  const BlockGrid grid = make_block_grid(v.info.dims, 4);
  ASSERT_EQ(summaries.size(), grid.block_count());
  size_t i = 0;
  for (uint32_t bz = 0; bz < grid.map[2]; ++bz)
    for (uint32_t by = 0; by < grid.map[1]; ++by)
      for (uint32_t bx = 0; bx < grid.map[0]; ++bx, ++i) {
        const auto [lo, hi] = test_support::block_apron_range(v, grid, bx, by, bz);
        ASSERT_EQ(summaries[i].first, lo) << i;
        ASSERT_EQ(summaries[i].second, hi) << i;
      }
}

// The maximum pyramid (convert --pyramid max), against a brute-force maximum of the 2x2x2 voxels
// (clamped at the level's end) of the level before, for every type, with uniform bricks beside
// busy ones (the converter fills a uniform run without reading it) and a NaN in the float case.
TEST(Scv, MaxPyramidLevelsAreTwoByTwoMaxima) {
  test_support::TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    DenseVolume v = test_support::synth(SynthShape::Noise, {133, 70, 41}, type);
    const Dims S = scv::brick_shape_for(type);
    for (uint32_t z = 0; z < 41; ++z)
      for (uint32_t y = 0; y < 70; ++y)
        for (uint32_t x = 0; x < 133; ++x)
          if ((x / S[0] + y / S[1] + z / S[2]) % 2 == 0) store_voxel(v, (size_t(z) * 70 + y) * 133 + x, 7.0);
    if (type == VoxelType::Float32) store_voxel(v, (size_t(5) * 70 + 40) * 133 + 100, NAN);
    ConvertOptions options;
    options.pyramid = scv::PyramidReduction::Max;
    const std::string path = convert_volume(dir, v, "max" + std::to_string(int(type)), options);
    const ScvReader reader(path);
    EXPECT_EQ(reader.header().pyramid, scv::PyramidReduction::Max);
    DenseVolume want = v;
    for (uint32_t l = 0; l < reader.levels().size(); ++l) {
      const std::string what = std::string(voxel_type_name(type)) + " level " + std::to_string(l);
      expect_same_voxels(reader.read_level(l), want, what);
      DenseVolume next;
      next.info = want.info;
      next.info.dims = scv::next_level_dims(want.info.dims);
      next.data.assign(next.info.byte_size(), 0);
      const Dims& d = want.info.dims;
      for (uint32_t k = 0; k < next.info.dims[2]; ++k)
        for (uint32_t j = 0; j < next.info.dims[1]; ++j)
          for (uint32_t i = 0; i < next.info.dims[0]; ++i) {
            double m = -INFINITY;
            bool nan = false;
            for (uint32_t c = 0; c < 8; ++c) {
              const double x = want.raw(std::min(2 * i + (c & 1), d[0] - 1), std::min(2 * j + (c >> 1 & 1), d[1] - 1),
                                        std::min(2 * k + (c >> 2), d[2] - 1));
              nan = nan || std::isnan(x);
              m = std::max(m, x);
            }
            store_voxel(next, (size_t(k) * next.info.dims[1] + j) * next.info.dims[0] + i, nan ? NAN : m);
          }
      want = std::move(next);
    }
  }
  // A mean file says so, and an unknown flag is refused with a message.
  const DenseVolume v = test_support::synth(SynthShape::Noise, {20, 20, 20}, VoxelType::UInt8);
  const std::string path = convert_volume(dir, v, "mean");
  EXPECT_EQ(ScvReader(path).header().pyramid, scv::PyramidReduction::Mean);
  std::vector<uint8_t> bytes = slurp_bytes(path);
  bytes[52] = 8;  // bit 3: unknown (bit 2 is the in-place flag of minor 3)
  const uint32_t crc = scv::crc32(bytes.data(), 128);
  std::memcpy(bytes.data() + 128, &crc, 4);
  write_bytes(path, bytes);
  try {
    ScvReader reader(path);
    ADD_FAILURE() << "unknown header flags accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown header flags"), std::string::npos) << e.what();
  }
}

// Uniform bricks are neither read for the block summaries inside them nor downsampled: their
// values are written from the brick's one value. Checkerboard of uniform and busy bricks, so
// that every uniform brick has busy neighbours whose voxels reach into its blocks' aprons, on
// several bands and slabs, for every voxel type.
TEST(Scv, UniformBricksBesideBusyOnesKeepExactSummariesAndMeans) {
  test_support::TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    DenseVolume v = test_support::synth(SynthShape::Noise, {150, 70, 70}, type);
    const Dims S = scv::brick_shape_for(type);
    size_t uniform = 0;
    for (uint32_t z = 0; z < 70; ++z)
      for (uint32_t y = 0; y < 70; ++y)
        for (uint32_t x = 0; x < 150; ++x)
          if ((x / S[0] + y / S[1] + z / S[2]) % 2 == 0) {
            store_voxel(v, (size_t(z) * 70 + y) * 150 + x, 3.0 + double(x / S[0]));
            ++uniform;
          }
    ASSERT_GT(uniform, 0u);
    const std::string path = convert_volume(dir, v, "u" + std::to_string(int(type)));
    const ScvReader reader(path);
    size_t empty = 0;
    for (const auto& b : reader.bricks(0)) empty += b.bytes == 0;
    EXPECT_GT(empty, 4u) << voxel_type_name(type);
    expect_file_matches(path, v);
  }
}

TEST(Scv, EmptyBricksCostNoPayload) {
  test_support::TempDir dir;
  DenseVolume v;
  v.info.dims = {128, 64, 64};
  v.data.assign(v.info.byte_size(), 7);
  v.data[5] = 200;  // one brick with content
  const ScvReader reader(convert_volume(dir, v, "e"));
  size_t empty = 0;
  for (const auto& b : reader.bricks(0)) empty += b.bytes == 0;
  EXPECT_EQ(empty, reader.bricks(0).size() - 1);
  EXPECT_EQ(reader.read_level(0).data, v.data);
}

TEST(Scv, NonFiniteFloatsRoundTripAndWidenRanges) {
  test_support::TempDir dir;
  DenseVolume v = test_support::synth(SynthShape::Noise, {20, 20, 20}, VoxelType::Float32);
  float* f = reinterpret_cast<float*>(v.data.data());
  f[0] = NAN;
  f[100] = INFINITY;
  const ScvReader reader(convert_volume(dir, v, "nf"));
  EXPECT_EQ(reader.read_level(0).data, v.data);
  EXPECT_TRUE(std::isinf(reader.bricks(0)[0].min) && reader.bricks(0)[0].min < 0);
  EXPECT_TRUE(std::isfinite(reader.header().value_min));
  EXPECT_EQ(reader.read_block_summaries(0)[0].second, INFINITY);
}

TEST(Scv, CorruptionIsDetectedAndNamed) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Noise, {64, 64, 40}, VoxelType::UInt16);
  const std::string path = convert_volume(dir, v, "c");
  const auto good = slurp_bytes(path);
  {  // a flipped byte inside the payload of brick (1, 0, 0)
    const ScvReader reader(path);
    const auto& e = reader.bricks(0)[1];
    auto bad = good;
    bad[e.offset + e.bytes / 2] ^= 0x5a;
    write_bytes(dir.file("bad.scv"), bad);
    const ScvReader corrupt(dir.file("bad.scv"));
    try {
      corrupt.read_level(0);
      FAIL() << "corruption not detected";
    } catch (const Error& err) {
      EXPECT_NE(std::string(err.what()).find("brick (1, 0, 0) of level 0"), std::string::npos) << err.what();
    }
  }
  auto truncated = good;
  truncated.resize(good.size() / 2);
  write_bytes(dir.file("trunc.scv"), truncated);
  EXPECT_THROW(ScvReader(dir.file("trunc.scv")), Error);
  auto magic = good;
  magic[1] = 'X';
  write_bytes(dir.file("magic.scv"), magic);
  EXPECT_FALSE(ScvReader::is_scv(dir.file("magic.scv")));
  EXPECT_THROW(ScvReader(dir.file("magic.scv")), Error);
  auto version = good;
  version[8] = 9;
  write_bytes(dir.file("version.scv"), version);
  try {
    ScvReader r(dir.file("version.scv"));
    FAIL();
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("version 9"), std::string::npos) << err.what();
  }
  auto header = good;
  header[20] ^= 1;  // dims changed: header CRC no longer matches
  write_bytes(dir.file("header.scv"), header);
  EXPECT_THROW(ScvReader(dir.file("header.scv")), Error);
  auto directory = good;
  directory[directory.size() - 30] ^= 0xff;  // inside the metadata/directory tail
  write_bytes(dir.file("dir.scv"), directory);
  EXPECT_THROW(ScvReader(dir.file("dir.scv")).read_level(0), Error);
}

TEST(Scv, SharedRawVolumesRoundTrip) {
  const std::string root = std::string(SPARSECAST_SOURCE_DIR) + "/../shared/data";
  if (!std::filesystem::exists(root)) GTEST_SKIP() << "shared data not found at " << root;
  test_support::TempDir dir;
  int checked = 0;
  for (const auto& folder : std::filesystem::directory_iterator(root)) {
    if (!folder.is_directory()) continue;
    for (const auto& file : std::filesystem::directory_iterator(folder.path())) {
      if (file.path().extension() != ".raw" || file.file_size() > (40u << 20)) continue;
      auto source = open_raw_source(file.path().string(), {});
      const std::string out = dir.file("shared.scv");
      ConvertOptions options;
      options.replace_output = true;  // one output path for every volume
      convert_to_scv(*source, out, options);
      const auto original = slurp_bytes(file.path().string());
      const ScvReader reader(out);
      EXPECT_EQ(reader.read_level(0).data, original) << file.path();
      ++checked;
    }
  }
  EXPECT_GT(checked, 10);
}

// Several slabs (z = 71: 32 + 32 + 7 for 8/16-bit, 16-deep for float), several bands (y = 45),
// odd dims everywhere, non-finite floats on slab and band boundaries; both input paths (band
// tasks reading their own rows of the raw file, and read_slices) give the same, correct file.
// y = 35: the last block row (28..34 with its apron) starts in the first band and reads three
// rows of the second.
TEST(Scv, EveryLevelMatchesAnIndependentPyramidOnBothInputPaths) {
  test_support::TempDir dir;
  for (const Dims dims : {Dims{70, 45, 71}, Dims{70, 35, 71}})
    for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
      SCOPED_TRACE(format_dims(dims));
      DenseVolume v = test_support::synth(SynthShape::Blobs, dims, type, 0.3);
      if (type == VoxelType::Int16)  // negative values exercise rounding half away from zero
        for (size_t i = 0; i < v.info.voxel_count(); i += 7) store_voxel(v, i, -double(i % 3000));
      if (type == VoxelType::Float32) {
        const size_t W = dims[0], H = dims[1];
        store_voxel(v, (31 * H + 10) * W + 5, NAN);
        store_voxel(v, (32 * H + 31) * W + 64, INFINITY);
        store_voxel(v, (16 * H + 32) * W + 69, -INFINITY);
      }
      const std::string stem = "m" + std::to_string(int(type)) + "y" + std::to_string(dims[1]);
      const std::string by_rows = convert_volume(dir, v, stem);
      expect_file_matches(by_rows, v);
      const std::string raw =
          dir.file(stem + "_" + format_dims(v.info.dims) + "_" + std::string(voxel_type_name(type)) + ".raw");
      ReadOnlySource source(open_raw_source(raw, {}));
      const std::string read = dir.file("r" + stem + ".scv");
      convert_to_scv(source, read, {});
      const ScvReader a(by_rows), b(read);
      for (uint32_t l = 0; l < a.levels().size(); ++l) {
        EXPECT_EQ(a.read_level(l).data, b.read_level(l).data) << l;
        EXPECT_EQ(a.read_block_summaries(l), b.read_block_summaries(l)) << l;
      }
    }
}
