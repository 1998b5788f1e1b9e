// Hostile inputs at the library level (issue 16): checked sizes, the .scv records and the
// semantic checks behind their CRCs, bounded JSON, one writer per output.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>
#include <type_traits>

#include <zstd.h>

#include "convert/brick_converter.hpp"
#include "util/atomic_file.hpp"
#include "maps/block_grid.hpp"
#include "core/checked.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"
#include "core/transfer_function.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "scv_patch.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using test_support::ScvPatch;

namespace {

std::string convert_synth(const test_support::TempDir& dir, Dims dims, VoxelType type) {
  const DenseVolume v = test_support::synth(SynthShape::Noise, dims, type);
  const std::string raw = dir.file("v_" + format_dims(dims) + "_" + std::string(voxel_type_name(type)) + ".raw");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  const std::string path = dir.file("v.scv");
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, path, {});
  return path;
}

// The Error text of opening (and reading every brick of) a brick file, "" if it reads.
std::string open_error(const std::string& path) {
  try {
    const ScvReader r(path);
    for (uint32_t l = 0; l < r.levels().size(); ++l) {
      const auto& lv = r.levels()[l];
      for (uint32_t z = 0; z < lv.bricks[2]; ++z)
        for (uint32_t y = 0; y < lv.bricks[1]; ++y)
          for (uint32_t x = 0; x < lv.bricks[0]; ++x) r.read_brick(l, x, y, z);
      r.read_block_summaries(l);
    }
    return "";
  } catch (const Error& e) {
    return e.what();
  }
}

std::string parse_error(const std::string& text) {
  try {
    parse_json(text, "test");
    return "";
  } catch (const Error& e) {
    return e.what();
  }
}

}  // namespace

TEST(Checked, ProductsSumsAndRangesNeverWrap) {
  EXPECT_EQ(checked::mul(1u << 20, 1u << 20, "x"), uint64_t(1) << 40);
  EXPECT_THROW(checked::mul(uint64_t(1) << 32, uint64_t(1) << 32, "x"), Error);  // 2^64 wraps to 0
  EXPECT_THROW(checked::add(~uint64_t(0) - 3, 8, "x"), Error);
  EXPECT_TRUE(checked::within(10, 5, 15));
  EXPECT_FALSE(checked::within(10, 6, 15));
  EXPECT_FALSE(checked::within(~uint64_t(0) - 7, 100, 4096));  // offset + size wraps past 2^64
  EXPECT_EQ(checked::ceil_div(4294967295u, 16u), 268435456u);   // (d + 15) / 16 wraps to 0
  // 4194304 x 2097152 x 2097152 uint8 = 2^64 bytes: wrapped to 0, it "matched" an empty file.
  try {
    checked::volume_bytes({4194304, 2097152, 2097152}, VoxelType::UInt8, "volume");
    FAIL() << "2^64 bytes accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("too large"), std::string::npos);
  }
  EXPECT_EQ(checked::volume_bytes({1073741824, 1, 1}, VoxelType::Float32, "v"), uint64_t(1) << 32);
}

TEST(ScvRecords, EveryRecordRoundTripsThroughItsOneEncoderAndDecoder) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 100; ++trial) {
    const scv::BrickEntry b{rng(), uint32_t(rng()), uint32_t(rng()), double(rng() % 1000) - 500, double(rng() % 1000)};
    uint8_t buf[scv::kLevelRecordBytes];
    scv::encode_brick_entry(b, buf);
    const scv::BrickEntry b2 = scv::decode_brick_entry(buf);
    EXPECT_EQ(b2.offset, b.offset);
    EXPECT_EQ(b2.bytes, b.bytes);
    EXPECT_EQ(b2.crc, b.crc);
    EXPECT_EQ(b2.min, b.min);
    EXPECT_EQ(b2.max, b.max);
    const scv::SummaryEntry s{rng(), uint32_t(rng()), uint32_t(rng())};
    scv::encode_summary_entry(s, buf);
    const scv::SummaryEntry s2 = scv::decode_summary_entry(buf);
    EXPECT_EQ(s2.offset, s.offset);
    EXPECT_EQ(s2.bytes, s.bytes);
    EXPECT_EQ(s2.crc, s.crc);
    scv::Directory d;
    for (int l = 0; l < 3; ++l) {
      scv::Level lv;
      for (int a = 0; a < 3; ++a) lv.dims[a] = uint32_t(rng()), lv.bricks[a] = uint32_t(rng()), lv.blocks[a] = uint32_t(rng());
      lv.brick_index_offset = rng();
      lv.summary_index_offset = rng();
      lv.raw_bytes = rng();
      lv.compressed_bytes = rng();
      d.levels.push_back(lv);
    }
    d.metadata_offset = rng();
    d.metadata_bytes = rng();
    const std::vector<uint8_t> bytes = scv::encode_directory(d);
    ASSERT_EQ(bytes.size(), scv::directory_bytes(3));
    const scv::Directory d2 = scv::decode_directory(bytes.data(), 3, "t");
    EXPECT_EQ(d2.metadata_offset, d.metadata_offset);
    EXPECT_EQ(d2.metadata_bytes, d.metadata_bytes);
    for (int l = 0; l < 3; ++l) {
      EXPECT_EQ(d2.levels[l].dims, d.levels[l].dims);
      EXPECT_EQ(d2.levels[l].bricks, d.levels[l].bricks);
      EXPECT_EQ(d2.levels[l].blocks, d.levels[l].blocks);
      EXPECT_EQ(d2.levels[l].brick_index_offset, d.levels[l].brick_index_offset);
      EXPECT_EQ(d2.levels[l].summary_index_offset, d.levels[l].summary_index_offset);
      EXPECT_EQ(d2.levels[l].raw_bytes, d.levels[l].raw_bytes);
      EXPECT_EQ(d2.levels[l].compressed_bytes, d.levels[l].compressed_bytes);
    }
    std::vector<uint8_t> bad = bytes;
    bad[20] ^= 1;
    EXPECT_THROW(scv::decode_directory(bad.data(), 3, "t"), Error);  // CRC
  }
  scv::Header h;
  h.type = VoxelType::UInt16;
  h.dims = {1000, 3000, 17};
  h.brick = scv::brick_shape_for(h.type);
  h.level_count = scv::level_count_for(h.dims, h.brick);
  h.spacing = {0.5, 0.25, 2};
  h.origin = {-3, 4, 5};
  h.value_min = -2;
  h.value_max = 7;
  h.directory_offset = 123456;
  uint8_t hb[scv::kHeaderBytes];
  scv::encode_header(h, hb);
  const scv::Header h2 = scv::decode_header(hb, "t");
  EXPECT_EQ(h2.dims, h.dims);
  EXPECT_EQ(h2.type, h.type);
  EXPECT_EQ(h2.level_count, h.level_count);
  EXPECT_EQ(h2.spacing.y, 0.25);
  EXPECT_EQ(h2.origin.x, -3);
  EXPECT_EQ(h2.value_max, 7);
  EXPECT_EQ(h2.directory_offset, h.directory_offset);
}

// The summary chunk payload: pairs (min, max) in the voxel type, little-endian, x fastest.
template <typename T>
void summary_pairs_round_trip(std::mt19937_64& rng) {
  const size_t n = 37;
  std::vector<T> pairs(2 * n), back(2 * n);
  for (size_t i = 0; i < n; ++i) {
    T a = T(rng() % 50000), b = T(rng() % 50000);
    if constexpr (std::is_floating_point_v<T>) a = T(a * 0.37 - 9000), b = T(b * -1.5);
    pairs[2 * i] = std::min(a, b), pairs[2 * i + 1] = std::max(a, b);
  }
  pairs[2] = pairs[3];  // a uniform block
  std::vector<uint8_t> bytes(2 * n * sizeof(T) + 1, 0xee);
  scv::encode_summary_pairs(pairs.data(), n, bytes.data());
  EXPECT_EQ(bytes.back(), 0xee) << "wrote past 2 n values";
  for (size_t i = 0; i < 2 * n; ++i) {  // the documented layout, value i at i * sizeof(T)
    T v;
    std::memcpy(&v, &bytes[i * sizeof(T)], sizeof(T));
    EXPECT_EQ(v, pairs[i]);
  }
  scv::decode_summary_pairs(bytes.data(), n, back.data(), "t", 2, 5);
  EXPECT_EQ(back, pairs);
  // Corrupt payloads: a pair with min > max, and (floats) a NaN, name the chunk.
  std::swap(pairs[6], pairs[7]);
  if (pairs[6] == pairs[7]) pairs[6] = pairs[7] + T(1);
  scv::encode_summary_pairs(pairs.data(), n, bytes.data());
  try {
    scv::decode_summary_pairs(bytes.data(), n, back.data(), "t", 2, 5);
    ADD_FAILURE() << "min > max decoded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'t': block summaries of layer 5 of level 2 are corrupt"), std::string::npos)
        << e.what();
  }
  if constexpr (std::is_floating_point_v<T>) {
    std::swap(pairs[6], pairs[7]);
    pairs[9] = std::numeric_limits<T>::quiet_NaN();
    scv::encode_summary_pairs(pairs.data(), n, bytes.data());
    EXPECT_THROW(scv::decode_summary_pairs(bytes.data(), n, back.data(), "t", 2, 5), Error);
  }
}

TEST(ScvRecords, SummaryChunkPairsRoundTripAndCorruptPairsAreNamed) {
  std::mt19937_64 rng(11);
  summary_pairs_round_trip<uint8_t>(rng);
  summary_pairs_round_trip<uint16_t>(rng);
  summary_pairs_round_trip<int16_t>(rng);
  summary_pairs_round_trip<float>(rng);
  scv::Level lv;
  lv.blocks = {7, 3, 2};
  EXPECT_EQ(scv::summary_chunk_bytes(lv, VoxelType::Int16), 7u * 3 * 2 * 2);
  EXPECT_EQ(scv::summary_chunk_bytes(lv, VoxelType::Float32), 7u * 3 * 2 * 4);
}

// A summary chunk whose CRC matches but whose pairs are not (min <= max): every summary read
// (doubles, packed, merged into larger blocks) names the layer; a chunk one byte short, too.
TEST(ScvHostile, ForgedSummaryChunkIsACleanError) {
  test_support::TempDir dir;
  const std::string path = convert_synth(dir, {100, 40, 40}, VoxelType::UInt16);
  ASSERT_EQ(open_error(path), "");
  const std::string bad = dir.file("bad.scv");
  auto forge = [&](bool short_chunk) {
    ScvPatch p = ScvPatch::load(path);
    const ScvReader r(path);
    const scv::Level& lv = r.levels()[0];
    std::vector<uint16_t> pairs(2 * size_t(lv.blocks[0]) * lv.blocks[1]);
    for (size_t i = 0; i < pairs.size(); i += 2) pairs[i] = 100, pairs[i + 1] = 200;
    pairs[2 * 5] = 300;  // block 5 of the layer: min 300 > max 200
    std::vector<uint8_t> payload(scv::summary_chunk_bytes(lv, VoxelType::UInt16));
    scv::encode_summary_pairs(pairs.data(), pairs.size() / 2, payload.data());
    if (short_chunk) payload.pop_back();
    std::string packed(ZSTD_compressBound(payload.size()), '\0');
    packed.resize(ZSTD_compress(packed.data(), packed.size(), payload.data(), payload.size(), 1));
    scv::SummaryEntry e;
    e.offset = p.append(packed);
    e.bytes = uint32_t(packed.size());
    e.crc = scv::crc32(packed.data(), packed.size());
    p.set_summary(0, 1, e);
    p.save(bad);
  };
  forge(false);
  const ScvReader r(bad);
  const ValueMapping m = make_value_mapping(VoxelType::UInt16, 0, 65535, 4096);
  const std::string words = "block summaries of layer 1 of level 0 are corrupt (min > max or NaN)";
  for (int way = 0; way < 3; ++way) {
    try {
      if (way == 0) r.read_block_summaries(0);
      if (way == 1) r.read_block_ranges(0, m);
      if (way == 2) r.read_block_ranges(0, m, 16);
      ADD_FAILURE() << "read " << way << " accepted the forged chunk";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  }
  EXPECT_NO_THROW(r.read_block_summaries(1));
  forge(true);
  EXPECT_NE(open_error(bad).find("block summaries of layer 1 of level 0 is corrupt (decompression failed)"),
            std::string::npos)
      << open_error(bad);
}

TEST(ScvRecords, LevelShapesDoNotWrapNear2To32) {
  EXPECT_EQ(scv::next_level_dims({4294967295u, 1, 2})[0], 2147483648u);  // (d + 1) / 2 wrapped to 0
  scv::Header h;
  h.dims = {4294967295u, 1, 1};
  h.brick = scv::brick_shape_for(VoxelType::UInt8);
  EXPECT_EQ(scv::level_count_for(h.dims, h.brick), 27u);
  EXPECT_EQ(scv::expected_level_shape(h, 0).bricks[0], 67108864u);  // (d + 63) / 64 wrapped to 0
}

// Files whose CRCs are all valid but whose numbers lie: each is one clean Error, read without
// allocating more than the file could hold.
TEST(ScvHostile, ForgedRecordsWithValidChecksumsAreCleanErrors) {
  test_support::TempDir dir;
  const std::string path = convert_synth(dir, {100, 40, 40}, VoxelType::UInt8);
  ASSERT_EQ(open_error(path), "");
  const std::string bad = dir.file("bad.scv");
  auto expect_error = [&](const ScvPatch& p, const std::string& words) {
    p.save(bad);
    const std::string e = open_error(bad);
    EXPECT_NE(e.find(words), std::string::npos) << "expected '" << words << "', got '" << e << "'";
  };
  {  // dims 4294967295 x 1 x 1 with a consistent level count: info said "bricks: 0 total"
    ScvPatch p = ScvPatch::load(path);
    p.header.dims = {4294967295u, 1, 1};
    p.header.level_count = scv::level_count_for(p.header.dims, p.header.brick);
    while (p.directory.levels.size() < p.header.level_count) p.directory.levels.push_back(p.directory.levels.back());
    p.write_header_and_directory();
    expect_error(p, "level 0");
  }
  {  // a brick entry whose offset + size wraps past 2^64
    ScvPatch p = ScvPatch::load(path);
    scv::BrickEntry e = p.brick(0, 0);
    e.offset = ~uint64_t(0) - 15;
    e.bytes = 64;
    p.set_brick(0, 0, e);
    expect_error(p, "brick (0, 0, 0) of level 0 beyond the end");
  }
  {  // a stored size beyond zstd's bound for the brick (within the file)
    ScvPatch p = ScvPatch::load(path);
    scv::BrickEntry e = p.brick(1, 0);
    e.offset = 0;
    e.bytes = uint32_t(p.bytes.size() - 1);
    p.set_brick(1, 0, e);
    expect_error(p, "exceeds the largest zstd frame");
  }
  {  // a summary entry whose offset + size wraps
    ScvPatch p = ScvPatch::load(path);
    scv::SummaryEntry s = p.summary(0, 1);
    s.offset = ~uint64_t(0) - 3;
    p.set_summary(0, 1, s);
    expect_error(p, "block summaries of layer 1 of level 0 beyond the end");
  }
  {  // an index whose offset + size wraps
    ScvPatch p = ScvPatch::load(path);
    p.directory.levels[0].brick_index_offset = ~uint64_t(0) - 31;
    p.write_header_and_directory();
    expect_error(p, "index beyond the end");
  }
  {  // metadata offset + size wraps
    ScvPatch p = ScvPatch::load(path);
    p.directory.metadata_offset = ~uint64_t(0);
    p.directory.metadata_bytes = 2;
    p.write_header_and_directory();
    expect_error(p, "corrupt metadata");
  }
  {  // an empty brick whose value is outside the voxel type (uint8_t(1e10) is undefined)
    ScvPatch p = ScvPatch::load(path);
    scv::BrickEntry e = p.brick(0, 0);
    e.bytes = 0;
    e.min = e.max = 1e10;
    p.set_brick(0, 0, e);
    expect_error(p, "value out of range");
  }
  {  // negative spacing; min > max; NaN origin
    ScvPatch p = ScvPatch::load(path);
    p.header.spacing.y = -1;
    p.write_header();
    expect_error(p, "invalid spacing");
    p = ScvPatch::load(path);
    p.header.value_min = 10;
    p.header.value_max = 5;
    p.write_header();
    expect_error(p, "invalid value range");
    p = ScvPatch::load(path);
    p.header.origin.z = NAN;
    p.write_header();
    expect_error(p, "non-finite origin");
  }
  {  // a newer major version names the version this build reads
    ScvPatch p = ScvPatch::load(path);
    uint8_t h[scv::kHeaderBytes];
    scv::encode_header(p.header, h);
    const uint16_t major = 3;  // the header's u16 at offset 8 (formats/scv.md), little-endian
    std::memcpy(h + 8, &major, 2);
    const uint32_t crc = scv::crc32(h, 128);
    std::memcpy(h + 128, &crc, 4);
    std::copy(h, h + scv::kHeaderBytes, p.bytes.begin());
    expect_error(p, "reads version 2.x");
  }
}

TEST(JsonInput, NestingSizeAndNumbersAreBoundedBeforeParsing) {
  std::string deep(kMaxJsonDepth, '[');
  deep += std::string(kMaxJsonDepth, ']');
  EXPECT_EQ(parse_error(deep), "");
  EXPECT_NE(parse_error("[" + deep + "]").find("nested deeper than 64"), std::string::npos);
  // 100,000 levels: the parser's recursion overflowed the stack (SIGSEGV) before.
  EXPECT_NE(parse_error(std::string(100000, '[')).find("nested deeper"), std::string::npos);
  // Brackets inside strings do not count.
  EXPECT_EQ(parse_error("{\"a\": \"" + std::string(1000, '[') + "\\\"\"}"), "");
  const std::string big = parse_error(R"({"points": [[0, 1, 1, 1, 0]], "camera": {"fov": 1e400}})");
  EXPECT_NE(big.find("1e400 (key 'fov') is outside the range of a double"), std::string::npos) << big;
  EXPECT_NE(parse_error("-1e999").find("outside the range"), std::string::npos);
  EXPECT_EQ(parse_error("[1e-400, 1.7976931348623157e308]"), "");  // underflow is 0; DBL_MAX is finite
  EXPECT_NE(parse_error("{\"a\": }").find("invalid JSON (byte"), std::string::npos);
  EXPECT_NE(parse_error(std::string(kMaxJsonBytes + 1, ' ')).find("at most 16 MiB"), std::string::npos);
  test_support::TempDir dir;
  try {
    read_json_file(dir.path().string(), "scene file");
    FAIL() << "a directory was read as JSON";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("is a directory"), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_json_file("/dev/zero", "scene file"), Error);
  EXPECT_THROW(read_json_file(dir.file("missing.json"), "scene file"), Error);
  // A transfer-function file nested deep: one Error, no crash.
  std::ofstream(dir.file("deep.json")) << std::string(100000, '[');
  EXPECT_THROW(TransferFunction::from_file(dir.file("deep.json")), Error);
}

TEST(TransferFunction, PointsNearTheLargestDoubleDoNotOverflowToBlack) {
  const TransferFunction tf = TransferFunction::ramp(-1e308, 1e308);
  EXPECT_NEAR(tf.evaluate(0)[3], 0.5, 1e-12);  // was 0: the span overflowed to infinity
  EXPECT_NEAR(tf.evaluate(5e307)[3], 0.75, 1e-12);
}

TEST(AtomicFile, NeverReplacesAFileThatAppearedWhileItWrote) {
  test_support::TempDir dir;
  const std::string out = dir.file("out.bin");
  {
    AtomicFile a(out);
    a.write("mine", 4);
    std::ofstream(out) << "theirs";  // another writer finished first
    try {
      a.commit();
      FAIL() << "replaced the other writer's file";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("another writer"), std::string::npos) << e.what();
    }
  }
  std::ifstream in(out);
  std::string text;
  in >> text;
  EXPECT_EQ(text, "theirs");
  EXPECT_FALSE(std::filesystem::exists(out + ".tmp-" + std::to_string(::getpid()))) << "temporary file left";
  {  // the file existed when the run started: replacing it is what the run is for
    AtomicFile b(out);
    b.write("mine", 4);
    b.commit();
  }
  {
    std::ifstream again(out);
    again >> text;
    EXPECT_EQ(text, "mine");
  }
  {  // --force: replace whatever is there
    const std::string out2 = dir.file("forced.bin");
    AtomicFile c(out2, Replace::kAlways);
    c.write("mine", 4);
    std::ofstream(out2) << "theirs";
    c.commit();
    std::ifstream again(out2);
    again >> text;
    EXPECT_EQ(text, "mine");
  }
  {  // convert without --force checked that nothing was there; a file that appeared after that
     // check but before this AtomicFile was made (the other convert finished first) stays too
    const std::string out3 = dir.file("raced.bin");
    std::ofstream(out3) << "theirs";
    AtomicFile d(out3, Replace::kNever);
    d.write("mine", 4);
    EXPECT_THROW(d.commit(), Error);
    std::ifstream again(out3);
    again >> text;
    EXPECT_EQ(text, "theirs");
  }
  EXPECT_THROW(AtomicFile(dir.path().string()), Error);  // -o DIR: refused before any work
}

TEST(ValueMapping, ConstantHugeFloatVolumesAndNaNSummariesStayDefined) {
  // lo + 1 == lo at 1e20: the scale was infinite and (v - lo) * inf = NaN reached uint32_t().
  const ValueMapping m = make_value_mapping(VoxelType::Float32, 1e20, 1e20, 4096);
  EXPECT_GT(m.hi, m.lo);
  EXPECT_TRUE(std::isfinite(m.scale));
  const uint32_t r = pack_block_range(1e20, 1e20, m);
  EXPECT_LE(r & 0xffff, r >> 16);
  // A forged summary of NaN: the widest range (never skipped), not undefined behaviour.
  EXPECT_EQ(pack_block_range(NAN, NAN, make_value_mapping(VoxelType::UInt8, 0, 255, 4096)), 0xffff0000u);
}
