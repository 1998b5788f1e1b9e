// TIFFs that lose data silently unless the reader looks (issue 27): multi-page files cut short,
// IFD chains that loop, strips and tiles whose streams decode past their size, and pages large
// enough to be read by rows. Every fixture is written here (libtiff, or bytes for the streams).
#include <gtest/gtest.h>
#include <tiffio.h>
#include <zlib.h>
#include <zstd.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"
#include "tiff_fixture.hpp"

using namespace sparsecast;
using namespace sparsecast::tiff_fixture;

namespace {

using test_support::slurp_bytes;
using test_support::write_bytes;

template <typename T>
void put(std::vector<uint8_t>& b, size_t at, T v) {
  if (b.size() < at + sizeof v) b.resize(at + sizeof v);
  std::memcpy(&b[at], &v, sizeof v);
}

std::vector<uint8_t> deflate(const std::vector<uint8_t>& data) {
  uLongf n = compressBound(uLong(data.size()));
  std::vector<uint8_t> out(n);
  EXPECT_EQ(compress2(out.data(), &n, data.data(), uLong(data.size()), 6), Z_OK);
  out.resize(n);
  return out;
}
std::vector<uint8_t> zstd(const std::vector<uint8_t>& data) {
  std::vector<uint8_t> out(ZSTD_compressBound(data.size()));
  out.resize(ZSTD_compress(out.data(), out.size(), data.data(), data.size(), 3));
  return out;
}

// A classic little-endian TIFF of one uint8 page whose strips (of `rows` rows) or tiles (rows x
// rows) hold `pieces` as stored: the codec streams are made by the test, so they can lie.
void crafted_tiff(const std::string& path, uint32_t w, uint32_t h, uint16_t compression, uint32_t rows, bool tiled,
                  const std::vector<std::vector<uint8_t>>& pieces) {
  std::vector<uint8_t> b = {'I', 'I', 42, 0, 0, 0, 0, 0};
  std::vector<uint32_t> offsets, counts;
  for (const auto& p : pieces) {
    offsets.push_back(uint32_t(b.size()));
    counts.push_back(uint32_t(p.size()));
    b.insert(b.end(), p.begin(), p.end());
  }
  auto array = [&](const std::vector<uint32_t>& v) {  // out of line unless one value
    if (v.size() == 1) return v[0];
    const uint32_t at = uint32_t(b.size());
    for (uint32_t x : v) put(b, b.size(), x);
    return at;
  };
  const uint32_t offsets_at = array(offsets), counts_at = array(counts);
  const uint32_t n = uint32_t(pieces.size());
  std::vector<std::tuple<uint16_t, uint16_t, uint32_t, uint32_t>> e = {
      {256, TIFF_LONG, 1, w}, {257, TIFF_LONG, 1, h}, {258, TIFF_SHORT, 1, 8}, {259, TIFF_SHORT, 1, compression},
      {262, TIFF_SHORT, 1, 1}};
  if (tiled) {
    e.insert(e.end(), {{277, TIFF_SHORT, 1, 1}, {322, TIFF_LONG, 1, rows}, {323, TIFF_LONG, 1, rows},
                       {324, TIFF_LONG, n, offsets_at}, {325, TIFF_LONG, n, counts_at}});
  } else {
    e.insert(e.end(), {{273, TIFF_LONG, n, offsets_at}, {277, TIFF_SHORT, 1, 1}, {278, TIFF_LONG, 1, rows},
                       {279, TIFF_LONG, n, counts_at}});
  }
  if (b.size() % 2) b.push_back(0);
  put(b, 4, uint32_t(b.size()));
  const size_t ifd = b.size();
  put(b, ifd, uint16_t(e.size()));
  for (size_t i = 0; i < e.size(); ++i) {
    const auto& [tag, type, count, value] = e[i];
    const size_t at = ifd + 2 + 12 * i;
    put(b, at, tag);
    put(b, at + 2, type);
    put(b, at + 4, count);
    if (type == TIFF_SHORT) put(b, at + 8, uint32_t(uint16_t(value)));
    else put(b, at + 8, value);
  }
  put(b, ifd + 2 + 12 * e.size(), uint32_t(0));
  write_bytes(path, b);
}

// Rows [y0, y1) of a page `w` wide from `v` (one slice), the bytes of a strip.
std::vector<uint8_t> rows_of(const DenseVolume& v, uint32_t y0, uint32_t y1) {
  const size_t row = v.info.dims[0];
  return {v.data.begin() + long(row * y0), v.data.begin() + long(row * y1)};
}

}  // namespace

TEST(HostileTiff, TruncatedMultiPageFilesNameThePageOrWarnWithAllowTruncated) {
  test_support::TempDir dir;
  const DenseVolume v = noise({24, 20, 5}, VoxelType::UInt8);
  const size_t slice = 24 * 20;
  for (const bool big : {false, true}) {
    const std::string whole = dir.file(big ? "big.tif" : "classic.tif");
    write_tiff(whole, v, {.rows_per_strip = 7, .big = big});
    const std::vector<uint8_t> bytes = slurp_bytes(whole);
    for (const int percent : {30, 50, 75, 95}) {
      const std::string cut = dir.file(std::to_string(percent) + (big ? "-big.tif" : ".tif"));
      write_bytes(cut, {bytes.begin(), bytes.begin() + long(bytes.size() * percent / 100)});
      SCOPED_TRACE(cut);
      RawReadOptions allow;
      allow.allow_truncated = true;
      auto s = open_slab_source(cut, allow);
      const uint32_t pages = s->info().dims[2];
      ASSERT_GE(pages, 1u);
      ASSERT_LT(pages, 5u);
      // The pages before the cut, exactly; the first that cannot be read is named.
      EXPECT_EQ(read_all(*s), std::vector<uint8_t>(v.data.begin(), v.data.begin() + long(slice * pages)));
      ASSERT_TRUE(s->metadata().contains("notes"));
      EXPECT_NE(s->metadata()["notes"].dump().find(std::to_string(pages) + " slice"), std::string::npos);
      expect_has(error_of(cut), {"'" + cut + "' page " + std::to_string(pages) + " is truncated", "--allow-truncated"});
    }
    // Cut inside page 0: no volume, even with --allow-truncated.
    const std::string early = dir.file(big ? "early-big.tif" : "early.tif");
    write_bytes(early, {bytes.begin(), bytes.begin() + 300});
    RawReadOptions allow;
    allow.allow_truncated = true;
    expect_has(error_of(early, allow), {"'" + early + "' page 0 is truncated"});
  }
}

TEST(HostileTiff, IfdChainThatLoopsIsAnError) {
  test_support::TempDir dir;
  const std::string path = dir.file("loop.tif");
  write_tiff(path, noise({8, 6, 3}, VoxelType::UInt8), {});
  std::vector<uint8_t> b = slurp_bytes(path);
  // Walk the chain to the last IFD, then point it back at the first (and, second file, at itself).
  uint32_t first = 0, at = 0, next = 0;
  std::memcpy(&first, &b[4], 4);
  for (next = first; next != 0;) {
    at = next;
    uint16_t n = 0;
    std::memcpy(&n, &b[at], 2);
    std::memcpy(&next, &b[at + 2 + 12 * n], 4);
  }
  uint16_t n = 0;
  std::memcpy(&n, &b[at], 2);
  put(b, at + 2 + 12 * n, first);
  write_bytes(path, b);
  expect_has(error_of(path), {"'" + path + "' page 3", "IFD chain loops", "page 2 points back to the IFD of page 0"});
  RawReadOptions allow;
  allow.allow_truncated = true;  // a loop is not a truncation
  expect_has(error_of(path, allow), {"IFD chain loops"});
  put(b, at + 2 + 12 * n, at);
  write_bytes(path, b);
  expect_has(error_of(path), {"IFD chain loops", "page 2 points back to the IFD of page 2"});
}

TEST(HostileTiff, StripsAndTilesThatDecodePastTheirSizeNameThePageAndPiece) {
  test_support::TempDir dir;
  const DenseVolume v = noise({24, 20, 1}, VoxelType::UInt8);
  const std::vector<uint8_t> tail(1080, 0x5A);
  for (const uint16_t compression : {uint16_t(COMPRESSION_ADOBE_DEFLATE), uint16_t(COMPRESSION_ZSTD)}) {
    auto encode = [&](const std::vector<uint8_t>& d) { return compression == COMPRESSION_ZSTD ? zstd(d) : deflate(d); };
    // Four strips of 5 rows (120 bytes); strip 1 decodes to 1 byte more, 2x and 10x.
    auto strips = [&](size_t extra) {
      std::vector<std::vector<uint8_t>> s;
      for (uint32_t k = 0; k < 4; ++k) {
        std::vector<uint8_t> d = rows_of(v, 5 * k, 5 * k + 5);
        if (k == 1) d.insert(d.end(), tail.begin(), tail.begin() + long(extra));
        s.push_back(encode(d));
      }
      return s;
    };
    const std::string exact = dir.file("exact.tif");
    crafted_tiff(exact, 24, 20, compression, 5, false, strips(0));
    auto s = open_slab_source(exact, {});
    EXPECT_EQ(read_all(*s), v.data);  // the control: exact streams read as written
    for (const size_t extra : {size_t(1), size_t(120), size_t(1080)}) {
      const std::string path = dir.file("long" + std::to_string(extra) + ".tif");
      crafted_tiff(path, 24, 20, compression, 5, false, strips(extra));
      SCOPED_TRACE(path);
      expect_has(error_of(path), {"'" + path + "' page 0", "strip 1 decodes to more than its 120 bytes"});
    }
    // One strip for the page, one byte long.
    std::vector<uint8_t> all = v.data;
    all.push_back(1);
    const std::string single = dir.file("single.tif");
    crafted_tiff(single, 24, 20, compression, 20, false, {encode(all)});
    expect_has(error_of(single), {"'" + single + "' page 0", "strip 0 decodes to more than its 480 bytes"});
    // 512 KiB of zeros and one byte more: the codec takes the whole stream in one step and
    // holds most of what it decodes, which must still be counted.
    std::vector<uint8_t> zeros(1024 * 512 + 1, 0);
    const std::string held = dir.file("held.tif");
    crafted_tiff(held, 1024, 512, compression, 512, false, {encode(zeros)});
    expect_has(error_of(held), {"'" + held + "' page 0", "strip 0 decodes to more than its 524288 bytes"});
    zeros.pop_back();
    crafted_tiff(held, 1024, 512, compression, 512, false, {encode(zeros)});
    EXPECT_EQ(read_all(*open_slab_source(held, {})), zeros);
    // A 32x32 page of 16x16 tiles; tile 2 decodes to twice its size.
    const DenseVolume t = noise({32, 32, 1}, VoxelType::UInt8);
    std::vector<std::vector<uint8_t>> tiles;
    for (uint32_t k = 0; k < 4; ++k) {
      std::vector<uint8_t> d;
      for (uint32_t r = 0; r < 16; ++r) {
        const size_t at = size_t(16 * (k / 2) + r) * 32 + 16 * (k % 2);
        d.insert(d.end(), t.data.begin() + long(at), t.data.begin() + long(at + 16));
      }
      if (k == 2) d.insert(d.end(), d.begin(), d.end());
      tiles.push_back(encode(d));
    }
    const std::string tiled = dir.file("tiled.tif");
    crafted_tiff(tiled, 32, 32, compression, 16, true, tiles);
    expect_has(error_of(tiled), {"'" + tiled + "' page 0", "tile 2 decodes to more than its 256 bytes"});
  }
}

// Pages over 64 MiB are read by rows (reads_rows), through strips, rows of strips too large to
// keep, and rows of tiles too large to keep: each band of rows equals the page read whole.
TEST(HostileTiff, LargePagesAreReadByRowsInEveryLayout) {
  test_support::TempDir dir;
  struct Case {
    uint32_t w, h;
    Layout layout;
  };
  const Case cases[] = {{8200, 8200, {.rows_per_strip = 64, .compression = COMPRESSION_ADOBE_DEFLATE}},
                        {8200, 8200, {.rows_per_strip = 8200, .compression = COMPRESSION_ADOBE_DEFLATE}},
                        {65600, 1030, {.tile_width = 1024, .tile_height = 1024, .compression = COMPRESSION_ADOBE_DEFLATE}}};
  for (const Case& c : cases) {
    DenseVolume v;
    v.info.dims = {c.w, c.h, 1};
    v.info.type = VoxelType::UInt8;
    v.data.assign(size_t(c.w) * c.h, 0);
    for (uint32_t y = 0; y < c.h; y += 3)  // a sparse pattern: rows and columns both matter
      for (uint32_t x = y % 17; x < c.w; x += 97) v.data[size_t(y) * c.w + x] = uint8_t(1 + (x + y) % 250);
    const std::string path = dir.file("large.tif");
    write_tiff(path, v, c.layout);
    SCOPED_TRACE(std::to_string(c.w) + "x" + std::to_string(c.h));
    auto s = open_slab_source(path, {});
    ASSERT_TRUE(s->reads_rows());
    for (const auto& [y, rows] : {std::pair<uint32_t, uint32_t>{0, 32}, {c.h - 130, 100}, {c.h - 29, 29}, {60, 10}}) {
      std::vector<uint8_t> got(size_t(rows) * c.w);
      s->read_rows(0, 1, y, rows, got.data());
      ASSERT_TRUE(std::equal(got.begin(), got.end(), v.data.begin() + long(size_t(y) * c.w))) << "rows from " << y;
    }
    EXPECT_EQ(read_all(*s), v.data);
  }
}
