// OME-Zarr export: the v0.5 (Zarr v3, sharding_indexed) shards parsed here byte by byte, with
// the index CRC-32C checked and every inner chunk decoded, must give each level's voxels.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "convert/brick_converter.hpp"
#include "convert/zarr_writer.hpp"
#include "util/error.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "io/zarr_codec.hpp"
#include "io/zarr_metadata.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

namespace {

std::vector<uint8_t> slurp_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

std::string convert_dense(const test_support::TempDir& dir, const DenseVolume& v, const std::string& stem) {
  const std::string raw = dir.file(stem + "_" + format_dims(v.info.dims) + "_" +
                                   std::string(voxel_type_name(v.info.type)) + ".raw");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  const std::string scv = dir.file(stem + ".scv");
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, scv, {});
  return scv;
}

struct ShardCounts {
  size_t shard_files = 0, missing_shards = 0, stored_chunks = 0, empty_chunks = 0;
};

// Rebuilds level `l` of a v0.5 store from its shard files alone; missing shards and empty inner
// chunks are the fill value 0.
std::vector<uint8_t> read_v3_level(const std::string& store, uint32_t l, size_t vs, ShardCounts& counts) {
  const std::string dir = store + "/" + std::to_string(l);
  const auto meta = nlohmann::json::parse(slurp_bytes(dir + "/zarr.json"));
  EXPECT_EQ(meta["zarr_format"], 3);
  EXPECT_EQ(meta["node_type"], "array");
  EXPECT_EQ(meta["fill_value"], 0);
  EXPECT_EQ(meta["chunk_key_encoding"]["configuration"]["separator"], "/");
  const auto shape = meta["shape"].get<std::vector<uint32_t>>();  // z, y, x
  const auto shard = meta["chunk_grid"]["configuration"]["chunk_shape"].get<std::vector<uint32_t>>();
  const auto& sharding = meta["codecs"].at(0);
  EXPECT_EQ(sharding["name"], "sharding_indexed");
  EXPECT_EQ(sharding["configuration"]["index_location"], "end");
  EXPECT_EQ(sharding["configuration"]["codecs"].at(1)["name"], "zstd");
  const auto chunk = sharding["configuration"]["chunk_shape"].get<std::vector<uint32_t>>();
  const size_t out_bytes = size_t(shape[0]) * shape[1] * shape[2] * vs;
  std::vector<uint8_t> out(out_bytes, 0);
  uint32_t n_inner[3], n_shard[3];
  for (int a = 0; a < 3; ++a) {
    EXPECT_EQ(shard[a] % chunk[a], 0u);
    n_inner[a] = shard[a] / chunk[a];
    n_shard[a] = (shape[a] + shard[a] - 1) / shard[a];
  }
  const size_t n = size_t(n_inner[0]) * n_inner[1] * n_inner[2];
  const size_t chunk_bytes = size_t(chunk[0]) * chunk[1] * chunk[2] * vs;
  std::vector<uint8_t> voxels(chunk_bytes);
  zarr::Codec codec;
  codec.kind = zarr::Compressor::Zstd;
  for (uint32_t sz = 0; sz < n_shard[0]; ++sz)
    for (uint32_t sy = 0; sy < n_shard[1]; ++sy)
      for (uint32_t sx = 0; sx < n_shard[2]; ++sx) {
        const std::string path = dir + "/c/" + std::to_string(sz) + "/" + std::to_string(sy) + "/" + std::to_string(sx);
        if (!std::filesystem::exists(path)) {
          ++counts.missing_shards;
          continue;
        }
        ++counts.shard_files;
        const std::vector<uint8_t> file = slurp_bytes(path);
        if (file.size() < 16 * n + 4) {
          ADD_FAILURE() << path << " is shorter than its index";
          continue;
        }
        const uint8_t* index = &file[file.size() - 16 * n - 4];
        uint32_t crc;
        std::memcpy(&crc, index + 16 * n, 4);
        EXPECT_EQ(crc, zarr::crc32c(index, 16 * n)) << path;
        for (size_t i = 0; i < n; ++i) {
          uint64_t offset, nbytes;
          std::memcpy(&offset, index + 16 * i, 8);
          std::memcpy(&nbytes, index + 16 * i + 8, 8);
          if (offset == ~uint64_t(0) && nbytes == ~uint64_t(0)) {
            ++counts.empty_chunks;
            continue;
          }
          ++counts.stored_chunks;
          if (offset > file.size() - 16 * n - 4 || nbytes > file.size() - 16 * n - 4 - offset) {
            ADD_FAILURE() << path << ": inner chunk " << i << " lies outside the chunk bytes";
            continue;
          }
          zarr::decode_chunk(codec, &file[offset], nbytes, voxels.data(), chunk_bytes, path);
          // Inner chunk (cz, cy, cx) in C order; copy the part inside the array.
          const uint32_t c[3] = {uint32_t(i / (size_t(n_inner[1]) * n_inner[2])), uint32_t(i / n_inner[2] % n_inner[1]),
                                 uint32_t(i % n_inner[2])};
          const uint32_t o[3] = {sz * shard[0] + c[0] * chunk[0], sy * shard[1] + c[1] * chunk[1],
                                 sx * shard[2] + c[2] * chunk[2]};
          EXPECT_TRUE(o[0] < shape[0] && o[1] < shape[1] && o[2] < shape[2]) << "a chunk outside the array is stored";
          for (uint32_t z = 0; z < chunk[0] && o[0] + z < shape[0]; ++z)
            for (uint32_t y = 0; y < chunk[1] && o[1] + y < shape[1]; ++y) {
              const uint32_t w = std::min(chunk[2], shape[2] - o[2]);
              std::memcpy(&out[((size_t(o[0] + z) * shape[1] + o[1] + y) * shape[2] + o[2]) * vs],
                          &voxels[(size_t(z) * chunk[1] + y) * chunk[2] * vs], size_t(w) * vs);
            }
        }
      }
  return out;
}

void check_v3_export(const std::string& scv, const test_support::TempDir& dir, Dims chunk, Dims shard,
                     bool expect_empty) {
  const ScvReader reader(scv);
  ZarrExportOptions o;
  o.zarr_version = 3;
  o.codec.kind = zarr::Compressor::Zstd;
  o.chunk = chunk;
  o.shard = shard;
  o.name = "t";
  const std::string store = dir.file("v3_" + std::to_string(chunk[0]) + ".zarr");
  const ZarrExportStats stats = export_ome_zarr(reader, store, o);
  ASSERT_GE(reader.levels().size(), 3u);
  EXPECT_EQ(stats.levels, reader.levels().size());
  const auto group = nlohmann::json::parse(slurp_bytes(store + "/zarr.json"));
  EXPECT_EQ(group["node_type"], "group");
  EXPECT_EQ(group["attributes"]["ome"]["version"], "0.5");
  EXPECT_EQ(group["attributes"]["ome"]["multiscales"][0]["datasets"].size(), reader.levels().size());
  ShardCounts counts;
  for (uint32_t l = 0; l < reader.levels().size(); ++l) {
    const std::vector<uint8_t> got = read_v3_level(store, l, voxel_size(reader.header().type), counts);
    const DenseVolume want = reader.read_level(l);
    EXPECT_TRUE(got == want.data) << "level " << l << " chunk " << format_dims(chunk);
  }
  EXPECT_EQ(counts.stored_chunks, stats.chunks - stats.empty_chunks);
  if (expect_empty) {
    EXPECT_GT(counts.empty_chunks + counts.missing_shards, 0u) << "the empty-chunk path was not exercised";
  }
  for (const auto& e : std::filesystem::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
}

}  // namespace

TEST(ZarrWriter, V05ShardsHoldEveryLevelsVoxels) {
  test_support::TempDir dir;
  // Odd dims, several levels (16-bit bricks are 32^3: 70x45x33 -> 35x23x17 -> 18x12x9).
  const DenseVolume v = test_support::synth(SynthShape::Blobs, {70, 45, 33}, VoxelType::UInt16, 0.03);
  const std::string scv = convert_dense(dir, v, "blobs");
  check_v3_export(scv, dir, {0, 0, 0}, {0, 0, 0}, true);                // chunk = brick, 4x4x4 chunks a shard
  check_v3_export(scv, dir, {16, 12, 8}, {32, 36, 16}, true);           // chunks across bricks, edge shards
}

TEST(ZarrWriter, EmptyBricksOfAnotherValueAreStored) {
  // Every brick that is one value 7 is "empty" in the .scv but is not the fill value 0: it must be
  // written, or a reader would see zeros.
  test_support::TempDir dir;
  DenseVolume v = test_support::synth(SynthShape::Blobs, {70, 45, 33}, VoxelType::UInt16, 0.03);
  for (size_t i = 0; i < v.data.size(); i += 2) {
    uint16_t x;
    std::memcpy(&x, &v.data[i], 2);
    x = uint16_t(std::min(65535, x + 7));
    std::memcpy(&v.data[i], &x, 2);
  }
  const std::string scv = convert_dense(dir, v, "offset");
  check_v3_export(scv, dir, {0, 0, 0}, {0, 0, 0}, false);
}

TEST(ZarrWriter, OptionsAreChecked) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Blobs, {40, 30, 20}, VoxelType::UInt8, 0.05);
  const ScvReader reader(convert_dense(dir, v, "o"));
  ZarrExportOptions o;
  o.zarr_version = 2;
  o.shard = {128, 64, 64};
  EXPECT_THROW(resolve_zarr_options(reader, o), Error);  // shards in v2
  o.zarr_version = 3;
  o.chunk = {32, 32, 32};
  o.shard = {48, 64, 64};
  EXPECT_THROW(resolve_zarr_options(reader, o), Error);  // not a multiple
  o.shard = {0, 0, 0};
  const ZarrExportOptions r = resolve_zarr_options(reader, o);
  EXPECT_EQ(r.shard, (Dims{128, 128, 128}));
  EXPECT_EQ(r.codec.typesize, 1u);
  o.codec.kind = zarr::Compressor::Zlib;
  EXPECT_THROW(resolve_zarr_options(reader, o), Error);  // not a v3 codec
  o.zarr_version = 4;
  EXPECT_THROW(resolve_zarr_options(reader, o), Error);
}

// The writer's v2 compressor and multiscales come from the module the reader parses them with:
// each written form parses back to what was written.
TEST(ZarrMetadata, V2CompressorAndMultiscalesRoundTrip) {
  for (const zarr::Compressor kind : {zarr::Compressor::None, zarr::Compressor::Blosc, zarr::Compressor::Zstd,
                                      zarr::Compressor::Zlib, zarr::Compressor::Gzip}) {
    zarr::Codec c;
    c.kind = kind;
    c.level = 5;
    const nlohmann::json j = zarr::v2_compressor_json(c);
    EXPECT_EQ(zarr::parse_v2_compressor(j, "t").kind, kind) << j.dump();
    if (kind != zarr::Compressor::None) EXPECT_EQ(j["id"], std::string(zarr::compressor_name(kind)));
  }
  EXPECT_EQ(zarr::v2_compressor_json({}).dump(), "null");
  EXPECT_THROW(zarr::parse_v2_compressor(nlohmann::json{{"id", "lzma"}}, "t"), Error);

  zarr::Multiscale m;
  m.name = "beetle";
  m.axes = {{"z", "space", ""}, {"y", "space", "micrometer"}, {"x", "", ""}};
  m.paths = {"0", "1"};
  m.scale = {{2, 1, 0.5}, {4, 2, 1}};
  m.translation = {{1, 0.5, 0.25}, {-3, 1, 0.5}};
  m.type = "max";
  m.metadata = {{"method", "t"}};
  for (const char* version : {"0.4", "0.5"}) {
    m.version = version;
    const nlohmann::json a = zarr::multiscales_attributes(m);
    const auto back = zarr::parse_multiscales(a, "t");
    ASSERT_TRUE(back) << a.dump();
    EXPECT_EQ(back->version, m.version);
    EXPECT_EQ(back->name, m.name);
    ASSERT_EQ(back->axes.size(), 3u);
    for (size_t k = 0; k < 3; ++k) {
      EXPECT_EQ(back->axes[k].name, m.axes[k].name);
      EXPECT_EQ(back->axes[k].type, m.axes[k].type);
      EXPECT_EQ(back->axes[k].unit, m.axes[k].unit);
    }
    EXPECT_EQ(back->paths, m.paths);
    EXPECT_EQ(back->scale, m.scale);
    EXPECT_EQ(back->translation, m.translation);
    EXPECT_EQ(back->type, m.type);
    EXPECT_EQ(back->metadata, m.metadata);
  }
  // 0.4 keeps the version in the multiscale, 0.5 in attributes.ome.
  m.version = "0.4";
  EXPECT_EQ(zarr::multiscales_attributes(m)["multiscales"][0]["version"], "0.4");
  m.version = "0.5";
  EXPECT_FALSE(zarr::multiscales_attributes(m)["ome"]["multiscales"][0].contains("version"));
  m.version = "0.3";
  EXPECT_THROW(zarr::multiscales_attributes(m), Error);
}

