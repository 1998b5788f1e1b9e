// The TIFF variants that Fiji and acquisition software write: BigTIFF, tiled pages, strips of any
// height, OME-TIFF (spacing, channels), and the errors for such files that lie. Every fixture is
// written here with libtiff and compared byte for byte with what the reader returns.
#include <gtest/gtest.h>
#include <tiffio.h>

#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>

#include "util/error.hpp"
#include "io/ome_xml.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"
#include "tiff_fixture.hpp"

using namespace sparsecast;
using namespace sparsecast::tiff_fixture;

namespace {

std::string ome_xml(const std::string& order, uint32_t w, uint32_t h, uint32_t z, uint32_t c, uint32_t t,
                    const std::string& physical) {
  return "<?xml version=\"1.0\" encoding=\"UTF-8\"?><OME xmlns=\"http://www.openmicroscopy.org/Schemas/OME/2016-06\">"
         "<Image ID=\"Image:0\"><Pixels ID=\"Pixels:0\" DimensionOrder=\"" + order + "\" Type=\"uint16\" SizeX=\"" +
         std::to_string(w) + "\" SizeY=\"" + std::to_string(h) + "\" SizeZ=\"" + std::to_string(z) + "\" SizeC=\"" +
         std::to_string(c) + "\" SizeT=\"" + std::to_string(t) + "\" " + physical +
         "><Channel ID=\"Channel:0:0\"/></Pixels></Image></OME>";
}

// Planes of a (Z, C, T) stack, in the page order of `order`, as one volume of z*c*t pages; `planes`
// holds plane (z, c, t) at z + Z * (c + C * t).
DenseVolume interleave(const DenseVolume& planes, const OmePixels& p) {
  DenseVolume out = planes;
  const size_t slice = planes.data.size() / planes.info.dims[2];
  for (uint32_t t = 0; t < p.size_time; ++t)
    for (uint32_t c = 0; c < p.size_c; ++c)
      for (uint32_t z = 0; z < p.size_z; ++z)
        std::memcpy(&out.data[slice * p.page(z, c, t)], &planes.data[slice * (z + p.size_z * (c + p.size_c * t))],
                    slice);
  return out;
}

// The 12 little-endian bytes of IFD entry `tag` in the first IFD of a classic TIFF written here.
size_t entry_at(const std::vector<char>& bytes, uint16_t tag) {
  uint32_t ifd = 0;
  uint16_t n = 0;
  std::memcpy(&ifd, &bytes[4], 4);
  std::memcpy(&n, &bytes[ifd], 2);
  for (uint16_t i = 0; i < n; ++i) {
    uint16_t t = 0;
    std::memcpy(&t, &bytes[ifd + 2 + 12 * i], 2);
    if (t == tag) return ifd + 2 + 12 * i;
  }
  ADD_FAILURE() << "no tag " << tag;
  return 0;
}

// Sets the (inline, single) value of `tag`, as a LONG, in the first IFD of the file at `path`.
void patch_value(const std::string& path, uint16_t tag, uint32_t value) {
  std::vector<char> bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const size_t entry = entry_at(bytes, tag);
  const uint16_t long_type = TIFF_LONG;  // libtiff writes small values as SHORT
  std::memcpy(&bytes[entry + 2], &long_type, 2);
  std::memcpy(&bytes[entry + 8], &value, 4);
  std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

const VoxelType kTypes[] = {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Float32};

}  // namespace

TEST(TiffFormats, TiledPagesOfEveryTypeWithClippedEdgeTiles) {
  test_support::TempDir dir;
  for (VoxelType type : kTypes)
    for (uint16_t compression : {COMPRESSION_NONE, COMPRESSION_ADOBE_DEFLATE}) {
      const DenseVolume v = noise({37, 23, 4}, type);
      const std::string path =
          dir.file("tiled" + std::to_string(int(type)) + "_" + std::to_string(compression) + ".tif");
      write_tiff(path, v, {.tile_width = 16, .tile_height = 16, .compression = compression});
      auto s = open_slab_source(path, {});
      EXPECT_EQ(s->info().dims, v.info.dims);
      EXPECT_EQ(s->info().type, type);
      EXPECT_EQ(read_all(*s), v.data) << path;
    }
}

TEST(TiffFormats, StripsOfSevenRowsOfEveryType) {
  test_support::TempDir dir;
  for (VoxelType type : kTypes) {
    const DenseVolume v = noise({37, 23, 3}, type);
    const std::string path = dir.file("strips" + std::to_string(int(type)) + ".tif");
    write_tiff(path, v, {.rows_per_strip = 7});
    auto s = open_slab_source(path, {});
    EXPECT_EQ(read_all(*s), v.data) << path;
    // Out of order, as the converter never does but a reader must allow.
    std::vector<uint8_t> last(v.data.size() / 3);
    s->read_slices(2, 1, last.data());
    s->read_slices(0, 1, last.data());
    EXPECT_TRUE(std::equal(last.begin(), last.end(), v.data.begin()));
  }
}

TEST(TiffFormats, BigTiffTiledAndStriped) {
  test_support::TempDir dir;
  for (VoxelType type : kTypes) {
    const DenseVolume v = noise({37, 23, 5}, type);
    const std::string tiled = dir.file("big_tiled" + std::to_string(int(type)) + ".tif");
    write_tiff(tiled, v, {.tile_width = 16, .tile_height = 32, .big = true});
    std::ifstream in(tiled, std::ios::binary);
    char magic[4] = {};
    in.read(magic, 4);
    ASSERT_EQ(std::string(magic, 4), std::string("II+\0", 4));  // a BigTIFF, not a classic one
    auto t = open_slab_source(tiled, {});
    EXPECT_EQ(t->description().rfind("tiff ", 0), 0u) << t->description();
    EXPECT_EQ(t->info().dims, v.info.dims);
    EXPECT_EQ(read_all(*t), v.data);
    const std::string striped = dir.file("big_strips" + std::to_string(int(type)) + ".tif");
    write_tiff(striped, v, {.rows_per_strip = 7, .big = true, .compression = COMPRESSION_LZW});
    auto s = open_slab_source(striped, {});
    EXPECT_EQ(read_all(*s), v.data);
  }
}

TEST(OmeTiff, OneChannelOfTwoInEitherOrderWithItsPhysicalSizes) {
  test_support::TempDir dir;
  for (const std::string order : {"XYZCT", "XYCZT"}) {
    OmePixels p;
    p.size_x = 37, p.size_y = 23, p.size_z = 3, p.size_c = 2, p.dimension_order = order;
    const DenseVolume planes = noise({37, 23, 6}, VoxelType::UInt16);
    const std::string path = dir.file("ome_" + order + ".ome.tif");
    write_tiff(path, interleave(planes, p), {.tile_width = 16, .tile_height = 16},
               ome_xml(order, 37, 23, 3, 2, 1, "PhysicalSizeX=\"0.25\" PhysicalSizeY=\"0.25\" PhysicalSizeZ=\"2\""));
    RawReadOptions options;
    options.channel = 1;
    auto s = open_slab_source(path, options);
    EXPECT_EQ(s->info().dims, (Dims{37, 23, 3}));
    EXPECT_EQ(s->info().spacing.x, 0.25);
    EXPECT_EQ(s->info().spacing.y, 0.25);
    EXPECT_EQ(s->info().spacing.z, 2.0);
    const size_t slice = planes.data.size() / 6;
    const std::vector<uint8_t> channel1(planes.data.begin() + std::ptrdiff_t(3 * slice), planes.data.end());
    EXPECT_EQ(read_all(*s), channel1) << order;
    expect_has(s->description(), {"ome-tiff", "channel 1 of 2"});
  }
}

TEST(OmeTiff, MixedUnitsBecomeMicrometresAndAMissingSizeStaysOne) {
  test_support::TempDir dir;
  const DenseVolume v = noise({20, 16, 2}, VoxelType::UInt8);
  const std::string path = dir.file("units.ome.tif");
  write_tiff(path, v, {},
             ome_xml("XYZCT", 20, 16, 2, 1, 1, "PhysicalSizeX=\"250\" PhysicalSizeXUnit=\"nm\" PhysicalSizeZ=\"1.5\""));
  auto s = open_slab_source(path, {});  // one channel: no --channel needed
  EXPECT_DOUBLE_EQ(s->info().spacing.x, 0.25);
  EXPECT_DOUBLE_EQ(s->info().spacing.y, 1.0);  // missing, in µm
  EXPECT_DOUBLE_EQ(s->info().spacing.z, 1.5);
  EXPECT_EQ(read_all(*s), v.data);
  // The unit travels with the metadata (the scale bar's): µm after the conversion.
  const nlohmann::json units = nlohmann::json{{"x", "\xC2\xB5m"}, {"y", "\xC2\xB5m"}, {"z", "\xC2\xB5m"}};
  EXPECT_EQ(s->metadata()["units"], units) << s->metadata().dump();
  const std::string nm = dir.file("nm.ome.tif");
  write_tiff(nm, v, {},
             ome_xml("XYZCT", 20, 16, 2, 1, 1,
                     "PhysicalSizeX=\"250\" PhysicalSizeXUnit=\"nm\" PhysicalSizeY=\"250\" PhysicalSizeYUnit=\"nm\" "
                     "PhysicalSizeZ=\"500\" PhysicalSizeZUnit=\"nm\""));
  EXPECT_EQ(open_slab_source(nm, {})->metadata()["units"], (nlohmann::json{{"x", "nm"}, {"y", "nm"}, {"z", "nm"}}));
}

TEST(OmeTiff, TimepointZeroUnlessAskedAndTheOthersSaidToBeSkipped) {
  test_support::TempDir dir;
  OmePixels p;
  p.size_x = 20, p.size_y = 16, p.size_z = 2, p.size_time = 3;
  const DenseVolume planes = noise({20, 16, 6}, VoxelType::UInt8);
  const std::string path = dir.file("time.ome.tif");
  write_tiff(path, interleave(planes, p), {}, ome_xml("XYZCT", 20, 16, 2, 1, 3, ""));
  auto s = open_slab_source(path, {});
  EXPECT_EQ(s->info().dims, (Dims{20, 16, 2}));
  const std::vector<uint8_t> t0(planes.data.begin(), planes.data.begin() + std::ptrdiff_t(planes.data.size() / 3));
  EXPECT_EQ(read_all(*s), t0);
  expect_has(s->description(), {"timepoint 0 of 3"});
  RawReadOptions options;
  options.timepoint = 2;
  auto t2 = open_slab_source(path, options);
  const std::vector<uint8_t> want(planes.data.begin() + std::ptrdiff_t(2 * t0.size()), planes.data.end());
  EXPECT_EQ(read_all(*t2), want);
  expect_has(t2->description(), {"timepoint 2 of 3"});
  options.timepoint = 3;
  expect_has(error_of(path, options), {"'" + path + "'", "--timepoint 3 does not exist", "3 timepoints"});
  const std::string raw = dir.file("v_4x4x4_uint8.raw");
  std::ofstream(raw, std::ios::binary) << std::string(64, 'x');
  expect_has(error_of(raw, options), {"'" + raw + "'", "--timepoint", "not a TIFF"});
}

TEST(OmeTiff, ChannelErrors) {
  test_support::TempDir dir;
  const DenseVolume v = noise({20, 16, 4}, VoxelType::UInt8);
  const std::string two = dir.file("two.ome.tif");
  write_tiff(two, v, {}, ome_xml("XYZCT", 20, 16, 2, 2, 1, ""));
  // Without --channel the source stands for both channels (channel 0 read; convert keeps both).
  const auto both = open_slab_source(two, {});
  EXPECT_EQ(both->channel_count(), 2u);
  EXPECT_EQ(read_all(*both), std::vector<uint8_t>(v.data.begin(), v.data.begin() + 20 * 16 * 2));
  RawReadOptions options;
  options.channel = 2;
  expect_has(error_of(two, options), {"'" + two + "'", "--channel 2 does not exist", "2 channels"});
  const std::string plain = dir.file("plain.tif");
  write_tiff(plain, v, {});
  expect_has(error_of(plain, options), {"'" + plain + "'", "not an OME-TIFF"});
  const std::string raw = dir.file("v_4x4x4_uint8.raw");
  std::ofstream(raw, std::ios::binary) << std::string(64, 'x');
  expect_has(error_of(raw, options), {"'" + raw + "'", "--channel", "not a TIFF"});
}

// OME-XML that lies or does not parse: an error where planes are asked for (--channel); without
// it the pages are read as z slices with a warning (files of multi-file OME sets converted so
// before OME-XML was read, and must still).
TEST(HostileTiff, OmeXmlThatLiesOrDoesNotParse) {
  test_support::TempDir dir;
  const DenseVolume v = noise({20, 16, 4}, VoxelType::UInt8);
  RawReadOptions channel0;
  channel0.channel = 0;
  const auto expect_pages_as_z = [&](const std::string& path) {
    auto s = open_slab_source(path, {});
    EXPECT_EQ(s->info().dims, v.info.dims) << path;
    EXPECT_EQ(read_all(*s), v.data) << path;
  };
  const std::string count = dir.file("count.ome.tif");
  write_tiff(count, v, {}, ome_xml("XYZCT", 20, 16, 3, 2, 1, ""));
  expect_has(error_of(count, channel0), {"'" + count + "'", "SizeZ*SizeC*SizeT = 3*2*1 = 6", "4 pages"});
  expect_pages_as_z(count);
  const std::string broken = dir.file("broken.ome.tif");
  write_tiff(broken, v, {}, "<OME><Image><Pixels SizeX=\"20\"</Image>");
  expect_has(error_of(broken, channel0), {"'" + broken + "'", "OME-XML does not parse"});
  expect_pages_as_z(broken);
  const std::string order = dir.file("order.ome.tif");
  write_tiff(order, v, {}, ome_xml("XYZZT", 20, 16, 4, 1, 1, ""));
  expect_has(error_of(order, channel0), {"'" + order + "'", "DimensionOrder"});
  const std::string size = dir.file("size.ome.tif");
  write_tiff(size, v, {}, ome_xml("XYZCT", 21, 16, 4, 1, 1, ""));
  expect_has(error_of(size, channel0), {"'" + size + "'", "21x16", "differs"});
  expect_pages_as_z(size);
  const std::string zero = dir.file("zero.ome.tif");
  write_tiff(zero, v, {}, ome_xml("XYZCT", 20, 16, 0, 1, 1, ""));
  expect_has(error_of(zero, channel0), {"'" + zero + "'", "SizeZ=\"0\""});
}

TEST(HostileTiff, TilesBeyondTheFileOrTooLarge) {
  test_support::TempDir dir;
  const DenseVolume v = noise({16, 16, 1}, VoxelType::UInt8);  // one tile: its offset is inline in the IFD
  const std::string offset = dir.file("offset.tif");
  write_tiff(offset, v, {.tile_width = 16, .tile_height = 16});
  patch_value(offset, TIFFTAG_TILEOFFSETS, 1u << 30);
  expect_has(error_of(offset), {"'" + offset + "' page 0", "tile 0", "passes the end of the file"});
  const std::string bytes = dir.file("bytes.tif");
  write_tiff(bytes, v, {.tile_width = 16, .tile_height = 16});
  patch_value(bytes, TIFFTAG_TILEBYTECOUNTS, 1u << 30);
  expect_has(error_of(bytes), {"'" + bytes + "' page 0", "tile 0", "passes the end of the file"});
  const std::string short_tile = dir.file("short.tif");
  write_tiff(short_tile, v, {.tile_width = 16, .tile_height = 16});
  patch_value(short_tile, TIFFTAG_TILEBYTECOUNTS, 100);
  expect_has(error_of(short_tile), {"'" + short_tile + "' page 0", "tiles hold 100 bytes"});
  const std::string huge = dir.file("huge.tif");
  write_tiff(huge, v, {.tile_width = 16, .tile_height = 16});
  patch_value(huge, TIFFTAG_TILEWIDTH, 1u << 16);
  patch_value(huge, TIFFTAG_TILELENGTH, 1u << 16);
  expect_has(error_of(huge), {"'" + huge + "'", "65536x65536 tiles"});
  const std::string strip = dir.file("strip.tif");
  write_tiff(strip, v, {.rows_per_strip = 16});
  patch_value(strip, TIFFTAG_STRIPOFFSETS, 1u << 30);
  expect_has(error_of(strip), {"'" + strip + "' page 0", "strip 0", "passes the end of the file"});
}

namespace {

// A 5x3x2 TIFF of `bits`-bit samples of `format`, striped (rows of 2) or tiled (16x16), whose
// sample i is `value(i)` (written in the file's native order by libtiff).
template <class T>
void write_typed_tiff(const std::string& path, uint16_t format, bool tiled, T (*value)(size_t)) {
  const uint32_t w = 5, h = 3, d = 2;
  TIFF* tif = TIFFOpen(path.c_str(), "w");
  ASSERT_NE(tif, nullptr);
  for (uint32_t z = 0; z < d; ++z) {
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, w);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, h);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, uint16_t(8 * sizeof(T)));
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
    TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, format);
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    if (tiled) {
      TIFFSetField(tif, TIFFTAG_TILEWIDTH, 16u);
      TIFFSetField(tif, TIFFTAG_TILELENGTH, 16u);
      std::vector<T> tile(256, T(99));
      for (uint32_t y = 0; y < h; ++y)
        for (uint32_t x = 0; x < w; ++x) tile[y * 16 + x] = value((size_t(z) * h + y) * w + x);
      ASSERT_GE(TIFFWriteEncodedTile(tif, 0, tile.data(), tmsize_t(tile.size() * sizeof(T))), 0);
    } else {
      TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 2u);
      std::vector<T> page(size_t(w) * h);
      for (size_t i = 0; i < page.size(); ++i) page[i] = value(size_t(z) * w * h + i);
      ASSERT_GE(TIFFWriteEncodedStrip(tif, 0, page.data(), tmsize_t(2 * w * sizeof(T))), 0);
      ASSERT_GE(TIFFWriteEncodedStrip(tif, 1, page.data() + 2 * w, tmsize_t(w * sizeof(T))), 0);
    }
    TIFFWriteDirectory(tif);
  }
  TIFFClose(tif);
}

template <class Kept>
std::vector<Kept> read_as(const std::string& path, VoxelType expected_type) {
  auto s = open_slab_source(path, {});
  EXPECT_EQ(s->info().type, expected_type);
  EXPECT_EQ(s->info().dims, (Dims{5, 3, 2}));
  const auto bytes = read_all(*s);
  std::vector<Kept> out(bytes.size() / sizeof(Kept));
  std::memcpy(out.data(), bytes.data(), bytes.size());
  return out;
}

}  // namespace

// int8 is kept as int16 (exact), uint32/int32/float64 as float32 (rounded to nearest), in strips
// and tiles; the .scv metadata says so.
TEST(TiffFormats, SampleTypesThatAreWidened) {
  test_support::TempDir dir;
  for (bool tiled : {false, true}) {
    SCOPED_TRACE(tiled ? "tiled" : "striped");
    const std::string p8 = dir.file("i8.tif"), pu32 = dir.file("u32.tif"), pi32 = dir.file("i32.tif"),
                      p64 = dir.file("f64.tif");
    write_typed_tiff<int8_t>(p8, SAMPLEFORMAT_INT, tiled, [](size_t i) { return int8_t(int(i) * 8 - 120); });
    write_typed_tiff<uint32_t>(pu32, SAMPLEFORMAT_UINT, tiled, [](size_t i) { return uint32_t(4000000000u - i * 3); });
    write_typed_tiff<int32_t>(pi32, SAMPLEFORMAT_INT, tiled, [](size_t i) { return int32_t(int(i) - 20); });
    write_typed_tiff<double>(p64, SAMPLEFORMAT_IEEEFP, tiled, [](size_t i) { return 0.1 * double(i) - 1e300 * (i == 7); });
    const auto i8 = read_as<int16_t>(p8, VoxelType::Int16);
    const auto u32 = read_as<float>(pu32, VoxelType::Float32);
    const auto i32 = read_as<float>(pi32, VoxelType::Float32);
    const auto f64 = read_as<float>(p64, VoxelType::Float32);
    for (size_t i = 0; i < 30; ++i) {
      EXPECT_EQ(i8[i], int(i) * 8 - 120) << i;
      EXPECT_EQ(u32[i], float(4000000000u - i * 3)) << i;
      EXPECT_EQ(i32[i], float(int(i) - 20)) << i;
      if (i == 7) EXPECT_EQ(f64[i], -std::numeric_limits<float>::infinity());
      else EXPECT_EQ(f64[i], float(0.1 * double(i))) << i;
    }
    auto s = open_slab_source(pu32, {});
    const auto meta = s->metadata();
    ASSERT_TRUE(meta.contains("notes")) << meta.dump();
    EXPECT_NE(meta["notes"][0].get<std::string>().find("uint32 samples stored as float32"), std::string::npos);
    EXPECT_TRUE(open_slab_source(p8, {})->metadata()["notes"][0].get<std::string>().find("(exact)") != std::string::npos);
  }
  // 64-bit integers have no voxel type that holds them: refused with the sample type named.
  const std::string p64i = dir.file("i64.tif");
  write_typed_tiff<int64_t>(p64i, SAMPLEFORMAT_INT, false, [](size_t i) { return int64_t(i); });
  expect_has(error_of(p64i), {"64-bit", "unsupported TIFF sample type"});
}

// The converter's waves over large pages: prepare_rows decodes the pieces (rows of tiles,
// strips) under a wave's rows once, tile by tile in parallel, and read_rows copies from them;
// rows outside them, or after a prepare too large to hold, are decoded by read_rows itself. Any
// page size takes both calls (only pages over 64 MiB are read by rows in a conversion). Widened
// samples (int8 kept as int16, float64 as float32) come out as read_slices gives them.
TEST(TiffFormats, PreparedRowsEqualThePageInTilesAndStrips) {
  test_support::TempDir dir;
  const Layout layouts[] = {{.tile_width = 16, .tile_height = 32, .compression = COMPRESSION_ADOBE_DEFLATE},
                            {.rows_per_strip = 7}};
  auto check = [](SlabSource& s, const std::vector<uint8_t>& all, const std::string& what) {
    const Dims d = s.info().dims;
    const size_t row = size_t(d[0]) * voxel_size(s.info().type), slice = row * d[1];
    auto expect_rows = [&](uint32_t z, uint32_t count, uint32_t y, uint32_t rows) {
      std::vector<uint8_t> got(row * rows * count), want;
      s.read_rows(z, count, y, rows, got.data());
      for (uint32_t k = 0; k < count; ++k)
        want.insert(want.end(), all.begin() + long(slice * (z + k) + row * y),
                    all.begin() + long(slice * (z + k) + row * (y + rows)));
      EXPECT_EQ(got, want) << what << ": slices " << z << "+" << count << ", rows " << y << "+" << rows;
    };
    const uint32_t h = d[1], last = d[2] - 1;
    for (const auto& [y, rows] : {std::pair<uint32_t, uint32_t>{0, std::min(h, 40u)}, {h / 2, h - h / 2}, {0, h}}) {
      s.prepare_rows(last / 2, d[2] - last / 2, y, rows);
      for (uint32_t b = y; b < y + rows; b += 9) expect_rows(last / 2, d[2] - last / 2, b, std::min(9u, y + rows - b));
      expect_rows(0, 1, 0, h);       // a slice not prepared (or prepared) whole
      expect_rows(last, 1, 0, h);    // partly outside the prepared rows
    }
  };
  for (VoxelType type : kTypes)
    for (const Layout& layout : layouts) {
      const DenseVolume v = noise({37, 71, 3}, type);
      const std::string path = dir.file("prepared" + std::to_string(int(type)) + "_" +
                                        std::to_string(layout.tile_width) + ".tif");
      write_tiff(path, v, layout);
      auto s = open_slab_source(path, {});
      check(*s, v.data, path);
    }
  for (bool tiled : {false, true}) {
    const std::string p8 = dir.file("pi8.tif"), p64 = dir.file("pf64.tif");
    write_typed_tiff<int8_t>(p8, SAMPLEFORMAT_INT, tiled, [](size_t i) { return int8_t(int(i) * 8 - 120); });
    write_typed_tiff<double>(p64, SAMPLEFORMAT_IEEEFP, tiled, [](size_t i) { return 0.1 * double(i); });
    for (const std::string& path : {p8, p64}) {
      auto s = open_slab_source(path, {});
      check(*s, read_all(*s), path + (tiled ? " tiled" : " striped"));
    }
  }
}
