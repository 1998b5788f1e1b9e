// Multi-channel brick files (formats/scv.md, minor version 2): the header and directory fields,
// every channel of a file read back equal to a single-channel file of that channel alone (voxels
// at every level, brick entries, block summaries, merged block ranges), the "channels" metadata
// and its checks, a channel out of range, and files of minor version 1 still read.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>

#include "convert/brick_converter.hpp"
#include "core/synth.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "scv_patch.hpp"
#include "test_helpers.hpp"
#include "util/error.hpp"

using namespace sparsecast;

namespace {

// A volume in memory, read slice by slice (the converter's read_slices path).
class MemorySource : public SlabSource {
 public:
  explicit MemorySource(DenseVolume v, std::string name = "memory") : v_(std::move(v)), name_(std::move(name)) {}
  const VolumeInfo& info() const override { return v_.info; }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    const size_t slice = v_.info.byte_size() / v_.info.dims[2];
    std::memcpy(dst, v_.data.data() + slice * z, slice * count);
  }
  std::string description() const override { return name_; }

 private:
  DenseVolume v_;
  std::string name_;
};

// Three different channels of one shape: blobs, noise-like shells, and a constant (empty bricks).
std::vector<DenseVolume> three_channels(Dims dims, VoxelType type) {
  std::vector<DenseVolume> out;
  out.push_back(test_support::synth(SynthShape::Blobs, dims, type, 0.2));
  out.push_back(test_support::synth(SynthShape::Shells, dims, type, 0.3));
  DenseVolume flat = out[0];
  const size_t vs = voxel_size(type);
  for (size_t i = 0; i < flat.data.size(); i += vs) {
    std::memset(&flat.data[i], 0, vs);
    flat.data[i] = 3;  // 3 in every type's low byte (float: a tiny denormal, still one value)
  }
  out.push_back(flat);
  return out;
}

ChannelInputs inputs_of(const std::vector<DenseVolume>& channels, std::vector<ChannelDisplay> display = {}) {
  ChannelInputs in;
  in.count = uint32_t(channels.size());
  in.open = [&channels](uint32_t c) {
    return std::unique_ptr<SlabSource>(std::make_unique<MemorySource>(channels[c], "channel " + std::to_string(c)));
  };
  in.display = std::move(display);
  return in;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(ScvChannels, HeaderCarriesTheCountUnderFlagTwoAndTheDirectoryRepeatsIt) {
  scv::Header h;
  h.dims = {10, 10, 10};
  h.brick = scv::brick_shape_for(h.type);
  h.level_count = scv::level_count_for(h.dims, h.brick);
  h.channels = 3;
  uint8_t b[scv::kHeaderBytes];
  scv::encode_header(h, b);
  uint16_t minor = 0;
  uint32_t flags = 0, count = 0;
  std::memcpy(&minor, b + 10, 2);
  std::memcpy(&flags, b + 52, 4);
  std::memcpy(&count, b + 132, 4);
  EXPECT_EQ(minor, 2);
  EXPECT_EQ(flags, scv::kFlagChannels);
  EXPECT_EQ(count, 3u);
  EXPECT_EQ(scv::decode_header(b, "x").channels, 3u);
  // One channel: what minor 1 wrote (flag clear, reserved 0).
  h.channels = 1;
  scv::encode_header(h, b);
  std::memcpy(&minor, b + 10, 2);
  std::memcpy(&flags, b + 52, 4);
  std::memcpy(&count, b + 132, 4);
  EXPECT_EQ(minor, 1);
  EXPECT_EQ(flags, 0u);
  EXPECT_EQ(count, 0u);
  EXPECT_EQ(scv::decode_header(b, "x").channels, 1u);
  // Flag 2 with a count outside 2..64 (offset 132 is outside the CRC: checked for range).
  for (uint32_t bad : {0u, 1u, 65u, 0xffffffffu}) {
    h.channels = 3;
    scv::encode_header(h, b);
    std::memcpy(b + 132, &bad, 4);
    const std::string e = error_of([&] { scv::decode_header(b, "f.scv"); });
    EXPECT_NE(e.find("'f.scv' has an invalid channel count"), std::string::npos) << bad << ": " << e;
  }
  // A flag this reader does not know is still refused.
  h.channels = 1;
  scv::encode_header(h, b);
  flags = 8;  // bit 3 (bit 2 is the in-place flag of minor 3)
  std::memcpy(b + 52, &flags, 4);
  const uint32_t crc = scv::crc32(b, 128);
  std::memcpy(b + 128, &crc, 4);
  EXPECT_NE(error_of([&] { scv::decode_header(b, "f.scv"); }).find("unknown header flags"), std::string::npos);
  // The directory's copy at offset 12.
  scv::Directory d;
  d.channels = 5;
  d.levels.resize(1);
  const auto dir = scv::encode_directory(d);
  std::memcpy(&count, dir.data() + 12, 4);
  EXPECT_EQ(count, 5u);
  EXPECT_EQ(scv::decode_directory(dir.data(), 1, "x").channels, 5u);
  d.channels = 1;
  const auto one = scv::encode_directory(d);
  std::memcpy(&count, one.data() + 12, 4);
  EXPECT_EQ(count, 0u);
}

// Every read of channel c of a 3-channel file equals the same read of a file of channel c alone,
// on odd dims (edge bricks and remainder blocks), for an integer and a float type.
TEST(ScvChannels, EachChannelReadsAsItsOwnSingleChannelFile) {
  test_support::TempDir dir;
  for (const VoxelType type : {VoxelType::UInt16, VoxelType::Float32}) {
    SCOPED_TRACE(voxel_type_name(type));
    const std::vector<DenseVolume> channels = three_channels({67, 45, 37}, type);
    const std::string multi = dir.file("multi.scv");
    ConvertOptions options;
    options.replace_output = true;
    uint32_t last_done = 0, last_total = 0;
    options.progress = [&](uint32_t done, uint32_t total) { last_done = done, last_total = total; };
    const ConvertStats stats = convert_channels_to_scv(inputs_of(channels), multi, options);
    EXPECT_EQ(last_total, 3u * 37);  // progress over all channels
    EXPECT_EQ(last_done, last_total);
    const ScvReader r(multi);
    ASSERT_EQ(r.channel_count(), 3u);
    EXPECT_EQ(r.channels().size(), 3u);
    double lo = INFINITY, hi = -INFINITY;
    uint64_t bricks = 0;
    for (uint32_t c = 0; c < 3; ++c) {
      SCOPED_TRACE("channel " + std::to_string(c));
      const std::string alone = dir.file("alone" + std::to_string(c) + ".scv");
      MemorySource source(channels[c]);
      convert_to_scv(source, alone, options);
      const ScvReader a(alone);
      ASSERT_EQ(a.levels().size(), r.levels().size());
      EXPECT_EQ(r.channel_range(c), std::make_pair(a.header().value_min, a.header().value_max));
      lo = std::min(lo, a.header().value_min), hi = std::max(hi, a.header().value_max);
      for (uint32_t l = 0; l < r.levels().size(); ++l) {
        EXPECT_EQ(r.read_level(l, c).data, a.read_level(l).data) << "level " << l;
        ASSERT_EQ(r.bricks(l, c).size(), a.bricks(l).size());
        bricks += r.bricks(l, c).size();
        for (size_t i = 0; i < a.bricks(l).size(); ++i) {
          EXPECT_EQ(r.bricks(l, c)[i].min, a.bricks(l)[i].min);
          EXPECT_EQ(r.bricks(l, c)[i].max, a.bricks(l)[i].max);
          EXPECT_EQ(r.bricks(l, c)[i].crc, a.bricks(l)[i].crc);
        }
        EXPECT_EQ(r.read_block_summaries(l, c), a.read_block_summaries(l));
        const ValueMapping m = make_value_mapping(type, r.header().value_min, r.header().value_max, 256);
        EXPECT_EQ(r.read_block_ranges(l, m, 16, c), a.read_block_ranges(l, m, 16));
        EXPECT_EQ(r.read_block_ranges(l, m, r.header().block_size, c), a.read_block_ranges(l, m));
        size_t in_layer = 0;
        r.for_each_summary_in_layer(l, 0, [&](size_t, double, double) { ++in_layer; }, c);
        EXPECT_EQ(in_layer, size_t(r.levels()[l].blocks[0]) * r.levels()[l].blocks[1]);
      }
      EXPECT_EQ(r.read_brick_slab(0, 1, c), a.read_brick_slab(0, 1));
      EXPECT_EQ(r.read_brick(0, 1, 1, 1, c), a.read_brick(0, 1, 1, 1));
    }
    // Channel 0 is what the calls without a channel read; the header's range spans all channels.
    EXPECT_EQ(r.read_level(0).data, channels[0].data);
    EXPECT_EQ(r.header().value_min, lo);
    EXPECT_EQ(r.header().value_max, hi);
    EXPECT_EQ(stats.bricks, bricks);
    EXPECT_EQ(stats.input_bytes, 3 * channels[0].info.byte_size());
    // Level records count every channel's bytes.
    EXPECT_EQ(r.levels()[0].raw_bytes, 3 * channels[0].info.byte_size());
  }
}

TEST(ScvChannels, AChannelOutOfRangeIsAnErrorInEveryCall) {
  test_support::TempDir dir;
  const std::vector<DenseVolume> channels = three_channels({20, 20, 20}, VoxelType::UInt8);
  const std::string path = dir.file("three.scv");
  convert_channels_to_scv(inputs_of(channels), path, {});
  const ScvReader r(path);
  const ValueMapping m = make_value_mapping(VoxelType::UInt8, 0, 255, 256);
  const auto none = [](size_t, double, double) {};
  const std::vector<std::function<void()>> calls = {
      [&] { r.bricks(0, 3); },
      [&] { r.read_brick(0, 0, 0, 0, 3); },
      [&] { r.read_brick_slab(0, 0, 3); },
      [&] { r.read_level(0, 3); },
      [&] { r.read_block_summaries(0, 3); },
      [&] { r.read_block_ranges(0, m, r.header().block_size, 3); },
      [&] { r.read_block_ranges(0, m, 16, 3); },
      [&] { r.for_each_block_summary(0, none, 3); },
      [&] { r.for_each_summary_in_layer(0, 0, none, 3); },
      [&] { r.channel_range(3); },
  };
  for (size_t i = 0; i < calls.size(); ++i) {
    const std::string e = error_of(calls[i]);
    EXPECT_NE(e.find("has no channel 3 (it has 3 channels, 0..2)"), std::string::npos) << "call " << i << ": " << e;
    EXPECT_NE(e.find(path), std::string::npos) << e;
  }
  // A single-channel file has channel 0 only.
  MemorySource one(channels[0]);
  const std::string single = dir.file("one.scv");
  convert_to_scv(one, single, {});
  EXPECT_NE(error_of([&] { ScvReader(single).read_level(0, 1); }).find("has no channel 1 (it has 1 channel, 0..0)"),
            std::string::npos);
}

TEST(ScvChannels, NamesColoursAndWindowsRoundTripThroughTheMetadata) {
  test_support::TempDir dir;
  const std::vector<DenseVolume> channels = three_channels({20, 20, 20}, VoxelType::UInt8);
  std::vector<ChannelDisplay> display(3);
  display[0].name = "nuclei";
  display[0].color = Vec3{0, 0, 1};
  display[0].window = std::pair{10.0, 150.0};
  display[1].name = "membrane";
  display[1].visible = false;
  display[2].color = Vec3{1, 0.5, 0.25};
  const std::string path = dir.file("named.scv");
  convert_channels_to_scv(inputs_of(channels, display), path, {});
  const ScvReader r(path);
  ASSERT_EQ(r.channels().size(), 3u);
  for (uint32_t c = 0; c < 3; ++c) {
    EXPECT_EQ(r.channels()[c].name, display[c].name);
    EXPECT_EQ(r.channels()[c].color.has_value(), display[c].color.has_value());
    if (display[c].color) EXPECT_EQ(r.channels()[c].color->y, display[c].color->y);
    EXPECT_EQ(r.channels()[c].window, display[c].window);
    EXPECT_EQ(r.channels()[c].visible, display[c].visible);
  }
  // Without display entries: default entries, no "channels" key.
  const std::string plain = dir.file("plain.scv");
  convert_channels_to_scv(inputs_of(channels), plain, {});
  const ScvReader p(plain);
  EXPECT_EQ(p.metadata().find("\"channels\""), std::string::npos);
  for (const ChannelDisplay& d : p.channels()) EXPECT_TRUE(d.name.empty() && !d.color && !d.window && d.visible);
}

TEST(ScvChannels, BadChannelEntriesAreErrorsNamingTheFile) {
  const auto entries = [](nlohmann::json list) { return nlohmann::json{{"channels", std::move(list)}}; };
  const nlohmann::json good = {{"name", "a"}, {"color", {0, 0.5, 1}}, {"window", {0, 10}}, {"visible", true}};
  EXPECT_EQ(scv::decode_channels(entries({good, good}), 2, "f.scv")[1].window->second, 10.0);
  EXPECT_EQ(scv::decode_channels(nullptr, 2, "f.scv").size(), 2u);  // metadata that is not JSON
  EXPECT_EQ(scv::decode_channels(nlohmann::json::object(), 3, "f.scv").size(), 3u);
  const auto with = [&](const char* key, nlohmann::json value) {
    nlohmann::json e = good;
    e[key] = std::move(value);
    return entries({good, e});
  };
  const std::vector<std::pair<nlohmann::json, std::string>> bad = {
      {entries({good}), "is not a list of 2 entries"},
      {entries(nlohmann::json::object()), "is not a list of 2 entries"},
      {entries({good, 3}), "entry 1 is not an object"},
      {with("name", 7), "\"name\" is not a string"},
      {with("color", {0, 0.5}), "\"color\" is not [r, g, b]"},
      {with("color", {0, 1.5, 0}), "\"color\" is not [r, g, b]"},
      {with("color", {-0.1, 0, 0}), "\"color\" is not [r, g, b]"},
      {with("color", {NAN, 0, 0}), "\"color\" is not [r, g, b]"},
      {with("color", {"red", 0, 0}), "\"color\" is not [r, g, b]"},
      {with("window", {10, 10}), "\"window\" is not [lo, hi]"},
      {with("window", {10, 5}), "\"window\" is not [lo, hi]"},
      {with("window", {0, INFINITY}), "\"window\" is not [lo, hi]"},
      {with("window", {0}), "\"window\" is not [lo, hi]"},
      {with("visible", 1), "\"visible\" is not true or false"},
  };
  for (const auto& [meta, want] : bad) {
    const nlohmann::json& m = meta;  // clang 14 (the sanitized build) captures no structured binding
    const std::string e = error_of([&] { scv::decode_channels(m, 2, "f.scv"); });
    EXPECT_NE(e.find("'f.scv'"), std::string::npos) << e;
    EXPECT_NE(e.find(want), std::string::npos) << meta.dump() << ": " << e;
  }
}

// The header's count and the directory's (under its CRC) must agree; a count in range that lies
// is caught there, and a bad "channels" entry fails the open, naming the file.
TEST(ScvChannels, AHeaderCountThatLiesAndBadMetadataFailTheOpen) {
  test_support::TempDir dir;
  const std::vector<DenseVolume> channels = three_channels({20, 20, 20}, VoxelType::UInt8);
  const std::string path = dir.file("three.scv");
  convert_channels_to_scv(inputs_of(channels), path, {});
  auto patch = test_support::ScvPatch::load(path);
  patch.bytes[132] = 2;  // outside the header's CRC
  const std::string lied = dir.file("lied.scv");
  patch.save(lied);
  EXPECT_NE(error_of([&] { ScvReader r(lied); }).find("channel counts 2 and 3 differ"), std::string::npos);
  patch = test_support::ScvPatch::load(path);
  const std::string meta = R"({"channels":[{"window":[5,1]},{},{}]})";
  patch.directory.metadata_offset = patch.append(meta);
  patch.directory.metadata_bytes = meta.size();
  patch.write_header_and_directory();
  const std::string bad = dir.file("bad_meta.scv");
  patch.save(bad);
  const std::string e = error_of([&] { ScvReader r(bad); });
  EXPECT_NE(e.find("'" + bad + "'"), std::string::npos) << e;
  EXPECT_NE(e.find("entry 0: \"window\""), std::string::npos) << e;
}

// A file written by sparsecast before channels existed (minor version 1, committed in
// tests/golden: `convert` of the 13x11x9 uint16 volume v = (7x + 3y + 11z) mod 1000 at commit
// 6c0b882) reads as one channel with a default entry; a single-channel file written now is still
// minor 1.
TEST(ScvChannels, AMinorOneFileStillReads) {
  const std::string old = std::string(SPARSECAST_SOURCE_DIR) + "/tests/golden/minor1_13x11x9_uint16.scv";
  const ScvReader r(old);
  uint8_t head[12];
  std::ifstream(old, std::ios::binary).read(reinterpret_cast<char*>(head), 12);
  EXPECT_EQ(head[10], 1);
  EXPECT_EQ(r.channel_count(), 1u);
  ASSERT_EQ(r.channels().size(), 1u);
  EXPECT_TRUE(r.channels()[0].name.empty() && r.channels()[0].visible);
  const DenseVolume v = r.read_level(0, 0);
  ASSERT_EQ(v.info.dims, (Dims{13, 11, 9}));
  for (uint32_t z = 0; z < 9; ++z)
    for (uint32_t y = 0; y < 11; ++y)
      for (uint32_t x = 0; x < 13; ++x) ASSERT_EQ(v.raw(x, y, z), double((7 * x + 3 * y + 11 * z) % 1000));
  EXPECT_EQ(r.channel_range(0), std::make_pair(r.header().value_min, r.header().value_max));
  test_support::TempDir dir;
  MemorySource source(v);
  const std::string now = dir.file("now.scv");
  convert_to_scv(source, now, {});
  std::ifstream(now, std::ios::binary).read(reinterpret_cast<char*>(head), 12);
  EXPECT_EQ(head[10], 1);
}

TEST(ScvChannels, ChannelsOfDifferentShapesAndCountsOutOfRangeAreRefused) {
  test_support::TempDir dir;
  std::vector<DenseVolume> channels = three_channels({20, 20, 20}, VoxelType::UInt8);
  channels[2] = test_support::synth(SynthShape::Blobs, {20, 20, 21}, VoxelType::UInt8, 0.2);
  const std::string out = dir.file("x.scv");
  std::string e = error_of([&] { convert_channels_to_scv(inputs_of(channels), out, {}); });
  EXPECT_NE(e.find("channel 2 (channel 2) is 20x20x21 uint8 but channel 0 is 20x20x20 uint8"), std::string::npos) << e;
  EXPECT_FALSE(std::filesystem::exists(out));
  ChannelInputs none = inputs_of(channels);
  none.count = 0;
  EXPECT_NE(error_of([&] { convert_channels_to_scv(none, out, {}); }).find("1..64 channels, not 0"), std::string::npos);
  none.count = 65;
  EXPECT_NE(error_of([&] { convert_channels_to_scv(none, out, {}); }).find("1..64 channels, not 65"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(out));
}
