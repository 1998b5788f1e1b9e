// Zarr v3 arrays (plain and sharded) and OME-Zarr 0.5 groups, written here (python3-zarr 2.13
// writes only v2) and read back through open_slab_source; each compared voxel for voxel. The v2
// fixtures written by zarr-python are in test_zarr_cli.cpp.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>

#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"
#include "zarr_v3_fixture.hpp"

using namespace sparsecast;
using sparsecast::test_support::V3Spec;

namespace {

std::vector<uint8_t> pattern_u16(uint64_t count) {
  std::vector<uint8_t> d(count * 2);
  for (uint64_t i = 0; i < count; ++i) {
    const uint16_t v = uint16_t(i * 7919 + 13);
    std::memcpy(&d[i * 2], &v, 2);
  }
  return d;
}

uint64_t product(const std::vector<uint64_t>& v) {
  uint64_t p = 1;
  for (uint64_t x : v) p *= x;
  return p;
}

// Reads every slice in slabs of `slab` (so that reads start and end inside chunk rows).
std::vector<uint8_t> read_all(SlabSource& s, uint32_t slab) {
  const auto& info = s.info();
  const size_t slice = size_t(info.dims[0]) * info.dims[1] * voxel_size(info.type);
  std::vector<uint8_t> out(slice * info.dims[2]);
  for (uint32_t z = 0; z < info.dims[2]; z += slab)
    s.read_slices(z, std::min(slab, info.dims[2] - z), out.data() + slice * z);
  return out;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

class ZarrV3 : public ::testing::Test {
 protected:
  std::vector<uint8_t> write(const V3Spec& s) {
    data_ = pattern_u16(product(s.shape));
    return test_support::write_v3_array(dir_.path() / "a.zarr", s, data_);
  }
  std::string path() const { return (dir_.path() / "a.zarr").string(); }
  void expect_reads(const V3Spec& s, const std::vector<uint8_t>& expected, Dims dims) {
    auto src = open_slab_source(path(), {});
    EXPECT_EQ(src->info().dims, dims);
    EXPECT_EQ(src->info().type, VoxelType::UInt16);
    for (uint32_t slab : {1u, 3u, 64u}) EXPECT_EQ(read_all(*src, slab), expected) << "slab " << slab;
    (void)s;
  }
  test_support::TempDir dir_;
  std::vector<uint8_t> data_;
};

TEST_F(ZarrV3, PlainChunksZstd) {
  V3Spec s;
  s.shape = {13, 17, 19};
  s.chunk = {5, 6, 7};
  s.codec.kind = zarr::Compressor::Zstd;
  const auto expected = write(s);
  ASSERT_EQ(expected, data_);
  expect_reads(s, expected, {19, 17, 13});
  EXPECT_TRUE(std::filesystem::exists(path() + "/c/2/2/2"));
}

TEST_F(ZarrV3, MissingChunksAreTheFillValue) {
  V3Spec s;
  s.shape = {9, 10, 11};
  s.chunk = {4, 4, 4};
  s.fill = 1234;
  s.fill_bits = 1234;
  s.codec.kind = zarr::Compressor::Gzip;
  s.skip = [](const std::vector<uint64_t>& c) { return (c[0] + c[1] + c[2]) % 3 == 1; };
  const auto expected = write(s);
  ASSERT_NE(expected, data_);  // some chunks really are missing
  expect_reads(s, expected, {11, 10, 9});
}

TEST_F(ZarrV3, ShardsWithEmptyInnerChunksIndexAtEnd) {
  V3Spec s;
  s.shape = {14, 21, 23};
  s.chunk = {8, 12, 14};  // shards: 2 x 2 x 2, edge shards partly outside the array
  s.inner = {4, 6, 7};
  s.codec.kind = zarr::Compressor::Gzip;
  s.fill = 99;
  s.fill_bits = 99;
  s.skip = [](const std::vector<uint64_t>& u) { return u == std::vector<uint64_t>{0, 1, 0} || u[2] == 3; };
  const auto expected = write(s);
  ASSERT_NE(expected, data_);
  expect_reads(s, expected, {23, 21, 14});
}

TEST_F(ZarrV3, ShardsIndexAtStartBloscBigEndianV2Keys) {
  V3Spec s;
  s.shape = {10, 9, 12};
  s.chunk = {4, 9, 6};
  s.inner = {2, 3, 3};
  s.codec.kind = zarr::Compressor::Blosc;
  s.codec.typesize = 2;
  s.big_endian = true;
  s.index_at_start = true;
  s.v2_keys = true;
  s.skip = [](const std::vector<uint64_t>& u) { return u[0] == 1 && u[1] == 1; };
  const auto expected = write(s);
  ASSERT_TRUE(std::filesystem::exists(path() + "/2.0.1"));
  expect_reads(s, expected, {12, 9, 10});
}

// Chunks (here inner chunks of shards) followed by their CRC-32C: read, and a flipped bit refused.
TEST_F(ZarrV3, ChunkCrc32cIsChecked) {
  V3Spec s;
  s.shape = {5, 6, 7};
  s.chunk = {4, 6, 8};
  s.inner = {2, 3, 4};
  s.codec.kind = zarr::Compressor::Zstd;
  s.chunk_crc32c = true;
  const auto expected = write(s);
  expect_reads(s, expected, {7, 6, 5});
  const std::string shard = path() + "/c/1/0/0";
  std::vector<uint8_t> bytes(std::filesystem::file_size(shard));
  std::ifstream(shard, std::ios::binary).read(reinterpret_cast<char*>(bytes.data()), std::streamsize(bytes.size()));
  bytes[2] ^= 0x10;  // inside inner chunk 0 (the index is at the end)
  test_support::write_file(shard, bytes);
  const std::string e = error_of([&] { read_all(*open_slab_source(path(), {}), 4); });
  EXPECT_NE(e.find("inner chunk 0.0.0 of shard c/1/0/0"), std::string::npos) << e;
  EXPECT_NE(e.find("fails its CRC-32C check"), std::string::npos) << e;
}

TEST_F(ZarrV3, TransposedChunks) {
  V3Spec s;
  s.shape = {6, 7, 8};
  s.chunk = {4, 5, 3};
  s.transpose = true;
  const auto expected = write(s);
  expect_reads(s, expected, {8, 7, 6});
}

TEST_F(ZarrV3, TwoDimensionalArrayIsOneSlice) {
  V3Spec s;
  s.shape = {17, 29};
  s.chunk = {8, 8};
  s.codec.kind = zarr::Compressor::Zstd;
  const auto expected = write(s);
  expect_reads(s, expected, {29, 17, 1});
}

TEST_F(ZarrV3, FiveDimensionsPickChannelAndTimepoint) {
  V3Spec s;
  s.shape = {3, 2, 5, 6, 7};
  s.chunk = {2, 2, 2, 4, 4};
  s.inner = {1, 1, 2, 2, 4};
  s.dimension_names = {"t", "c", "z", "y", "x"};
  const auto all = write(s);
  RawReadOptions o;
  o.channel = 1;
  o.timepoint = 2;
  auto src = open_slab_source(path(), o);
  ASSERT_EQ(src->info().dims, (Dims{7, 6, 5}));
  const size_t volume = 5 * 6 * 7 * 2;
  const std::vector<uint8_t> want(all.begin() + (2 * 2 + 1) * volume, all.begin() + (2 * 2 + 2) * volume);
  EXPECT_EQ(read_all(*src, 2), want);
  // Without --channel: the source stands for both channels and reads channel 0; with it, for one.
  EXPECT_EQ(src->channel_count(), 1u);
  RawReadOptions t2;
  t2.timepoint = 2;
  auto both = open_slab_source(path(), t2);
  EXPECT_EQ(both->channel_count(), 2u);
  EXPECT_EQ(read_all(*both, 2), std::vector<uint8_t>(all.begin() + (2 * 2) * volume, all.begin() + (2 * 2 + 1) * volume));
  o.channel = 2;
  EXPECT_NE(error_of([&] { open_slab_source(path(), o); }).find("--channel 2 does not exist"), std::string::npos);
}

TEST_F(ZarrV3, OmeZarr05Group) {
  V3Spec s;
  s.shape = {6, 8, 10};
  s.chunk = {3, 4, 5};
  data_ = pattern_u16(product(s.shape));
  const auto expected = test_support::write_v3_array(dir_.path() / "g.zarr" / "s0", s, data_);
  s.shape = {3, 4, 5};
  test_support::write_v3_array(dir_.path() / "g.zarr" / "s1", s, pattern_u16(60));
  nlohmann::json axes = nlohmann::json::array();
  for (const char* a : {"z", "y", "x"}) axes.push_back({{"name", a}, {"type", "space"}, {"unit", "micrometer"}});
  nlohmann::json ds = nlohmann::json::array();
  ds.push_back({{"path", "s0"}, {"coordinateTransformations", {{{"type", "scale"}, {"scale", {2.0, 0.5, 0.25}}},
                                                              {{"type", "translation"}, {"translation", {1.0, 2.0, 3.0}}}}}});
  ds.push_back({{"path", "s1"}, {"coordinateTransformations", {{{"type", "scale"}, {"scale", {4.0, 1.0, 0.5}}}}}});
  const nlohmann::json group = {{"zarr_format", 3}, {"node_type", "group"},
                                {"attributes", {{"ome", {{"version", "0.5"},
                                                         {"multiscales", {{{"axes", axes}, {"datasets", ds}}}}}}}}};
  std::ofstream(dir_.path() / "g.zarr" / "zarr.json") << group.dump();
  const std::string g = (dir_.path() / "g.zarr").string();
  auto src = open_slab_source(g, {});
  EXPECT_EQ(src->info().dims, (Dims{10, 8, 6}));
  EXPECT_DOUBLE_EQ(src->info().spacing.x, 0.25);
  EXPECT_DOUBLE_EQ(src->info().spacing.y, 0.5);
  EXPECT_DOUBLE_EQ(src->info().spacing.z, 2.0);
  EXPECT_DOUBLE_EQ(src->info().origin.x, 3.0 - 0.125);  // the corner: half a voxel before the centre
  EXPECT_DOUBLE_EQ(src->info().origin.z, 1.0 - 1.0);
  EXPECT_EQ(read_all(*src, 4), expected);
  EXPECT_EQ(src->metadata()["units"]["x"], "micrometer");
  EXPECT_EQ(src->metadata()["format"], "OME-Zarr 0.5");
  RawReadOptions o;
  o.level = 1;
  EXPECT_EQ(open_slab_source(g, o)->info().dims, (Dims{5, 4, 3}));
  EXPECT_DOUBLE_EQ(open_slab_source(g, o)->info().spacing.z, 4.0);
  // The level's array given directly still takes the group's transforms.
  EXPECT_DOUBLE_EQ(open_slab_source(g + "/s1", {})->info().spacing.x, 0.5);
  EXPECT_DOUBLE_EQ(open_slab_source(g + "/s1/", {})->info().spacing.z, 4.0);
  o.level = 2;
  EXPECT_NE(error_of([&] { open_slab_source(g, o); }).find("--level 2 does not exist"), std::string::npos);
}

// A shard whose index fails its CRC, and one whose index points past the file.
TEST_F(ZarrV3, HostileShards) {
  V3Spec s;
  s.shape = {4, 4, 4};
  s.chunk = {4, 4, 4};
  s.inner = {2, 2, 2};
  write(s);
  const std::string shard = path() + "/c/0/0/0";
  std::vector<uint8_t> bytes(std::filesystem::file_size(shard));
  std::ifstream(shard, std::ios::binary).read(reinterpret_cast<char*>(bytes.data()), std::streamsize(bytes.size()));
  const size_t index = bytes.size() - 8 * 16 - 4;
  auto patched = bytes;
  patched[index + 3] ^= 0x40;
  test_support::write_file(shard, patched);
  std::string e = error_of([&] { read_all(*open_slab_source(path(), {}), 4); });
  EXPECT_NE(e.find("CRC-32C"), std::string::npos) << e;
  EXPECT_NE(e.find("c/0/0/0"), std::string::npos) << e;
  // Inner chunk 1's offset beyond the shard, with a valid CRC.
  patched = bytes;
  patched[index + 16 + 5] = 0x7f;
  const uint32_t crc = zarr::crc32c(&patched[index], 8 * 16);
  std::memcpy(&patched[index + 8 * 16], &crc, 4);
  test_support::write_file(shard, patched);
  e = error_of([&] { read_all(*open_slab_source(path(), {}), 4); });
  EXPECT_NE(e.find("beyond the shard"), std::string::npos) << e;
  EXPECT_NE(e.find("inner chunk 0.0.1 of shard c/0/0/0"), std::string::npos) << e;
  // A shard shorter than its index.
  test_support::write_file(shard, std::vector<uint8_t>(bytes.begin(), bytes.begin() + 40));
  e = error_of([&] { read_all(*open_slab_source(path(), {}), 4); });
  EXPECT_NE(e.find("smaller than its index"), std::string::npos) << e;
}

// A FIFO named like a chunk is refused, not opened for a read that would block.
TEST_F(ZarrV3, FifoChunkIsRefused) {
  V3Spec s;
  s.shape = {2, 2, 2};
  s.chunk = {2, 2, 2};
  write(s);
  std::filesystem::remove(path() + "/c/0/0/0");
  ASSERT_EQ(::mkfifo((path() + "/c/0/0/0").c_str(), 0600), 0);
  const std::string e = error_of([&] { read_all(*open_slab_source(path(), {}), 2); });
  EXPECT_NE(e.find("c/0/0/0"), std::string::npos) << e;
  EXPECT_NE(e.find("not a regular file"), std::string::npos) << e;
  // And one named like the metadata: refused before the JSON reader opens it (which would block).
  std::filesystem::remove(path() + "/zarr.json");
  ASSERT_EQ(::mkfifo((path() + "/zarr.json").c_str(), 0600), 0);
  const std::string m = error_of([&] { read_all(*open_slab_source(path(), {}), 2); });
  EXPECT_NE(m.find("zarr.json"), std::string::npos) << m;
  EXPECT_NE(m.find("not a regular file"), std::string::npos) << m;
}

TEST_F(ZarrV3, HostileMetadata) {
  V3Spec s;
  s.shape = {4, 4, 4};
  s.chunk = {2, 2, 2};
  write(s);
  const auto meta_path = dir_.path() / "a.zarr" / "zarr.json";
  nlohmann::json meta;
  std::ifstream(meta_path) >> meta;
  const auto expect_error = [&](nlohmann::json m, const std::string& words) {
    std::ofstream(meta_path) << m.dump();
    const std::string e = error_of([&] { read_all(*open_slab_source(path(), {}), 4); });
    EXPECT_NE(e.find(words), std::string::npos) << words << " in: " << e;
    EXPECT_NE(e.find("a.zarr"), std::string::npos) << e;
  };
  auto m = meta;
  m["codecs"].push_back({{"name", "lzma"}});
  expect_error(m, "codec \"lzma\" is not supported");
  m = meta;
  m["chunk_grid"]["configuration"]["chunk_shape"] = {2, 0, 2};
  expect_error(m, "zero dimension");
  m = meta;
  m["shape"] = {4, 4, uint64_t(1) << 40};
  expect_error(m, "too large");
  m = meta;
  m["chunk_grid"]["configuration"]["chunk_shape"] = {2, 2};
  expect_error(m, "dimensions");
  m = meta;
  m["data_type"] = "complex64";
  expect_error(m, "complex64");
  m = meta;
  m["codecs"] = {{{"name", "sharding_indexed"}, {"configuration", {{"chunk_shape", {1, 1, 1}}, {"codecs", {{{"name", "bytes"}}}},
                                                                      {"index_codecs", {{{"name", "bytes"}}}}, {"index_location", "middle"}}}}};
  expect_error(m, "index_location");
}

}  // namespace
