// Hostile inputs for the input readers (from an adversarial run): each must end in
// one sparsecast::Error that names the file and the field, never a crash, a hang, a wrapped size
// or a huge allocation. Every fixture is small and written here; no test reads a huge volume.
#include <gtest/gtest.h>
#include <tiffio.h>
#include <zlib.h>

#include <chrono>
#include <cstring>
#include <fstream>

#include "util/error.hpp"
#include "io/raw_volume.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

namespace {

void write_file(const std::string& path, const std::string& text, const std::vector<uint8_t>& data = {}) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  out.write(reinterpret_cast<const char*>(data.data()), std::streamsize(data.size()));
}

// The message of the Error that opening `path` throws, or "" (and a failure) when it opens.
std::string open_error(const std::string& path, const RawReadOptions& options = {}) {
  try {
    auto s = open_slab_source(path, options);
    ADD_FAILURE() << path << " opened as " << format_dims(s->info().dims) << " " << voxel_type_name(s->info().type);
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << "not one line: " << message;
    return message;
  }
  return "";
}

// Expects open_error(path) to contain each of `parts`.
void expect_open_error(const std::string& path, std::initializer_list<std::string> parts) {
  const std::string message = open_error(path);
  for (const std::string& p : parts)
    EXPECT_NE(message.find(p), std::string::npos) << "'" << p << "' not in: " << message;
}

// All voxels of a small source, read front to back.
std::vector<uint8_t> read_all(SlabSource& s) {
  std::vector<uint8_t> out(s.info().byte_size());
  s.read_slices(0, s.info().dims[2], out.data());
  return out;
}

const std::vector<uint8_t> kVoxels = {1, 2, 3, 4, 5, 6, 7, 8};  // a 2x2x2 uint8 volume
const std::string kHeader = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\n";

}  // namespace

TEST(HostileNrrd, SizesWhoseByteCountWrapsAreTooLarge) {
  test_support::TempDir dir;
  // 2^30 cubed is 2^90 bytes: 0 in 64 bits, so 64 data bytes passed the truncation check.
  write_file(dir.file("w.nrrd"), "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1073741824 1073741824 1073741824\n"
                                 "encoding: raw\n\n", std::vector<uint8_t>(64));
  expect_open_error(dir.file("w.nrrd"), {"w.nrrd", "sizes", "too large"});
}

TEST(HostileNrrd, HeaderMustEndWithABlankLineAndHoldOnlyFields) {
  test_support::TempDir dir;
  // No blank line: the header text itself became the voxels (byte skip 1 from offset "-1").
  write_file(dir.file("n.nrrd"), kHeader + "encoding: raw\nbyte skip: 1\n");
  expect_open_error(dir.file("n.nrrd"), {"n.nrrd", "blank line"});
  write_file(dir.file("m.nrrd"), kHeader + "encoding: raw\n");  // and without a byte skip
  expect_open_error(dir.file("m.nrrd"), {"m.nrrd", "blank line"});
  write_file(dir.file("l.nrrd"), "NRRD0004\ntype: uchar\nnot a field\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n",
             kVoxels);
  expect_open_error(dir.file("l.nrrd"), {"l.nrrd", "line 3", "not a field"});
  // Comments, key/value pairs and unknown fields are fine; so is CRLF.
  write_file(dir.file("ok.nrrd"),
             "NRRD0004\r\n# c\r\ntype: uchar\r\ndimension: 3\r\nsizes: 2 2 2\r\nkinds: domain domain domain\r\n"
             "my key:=my: value\r\nencoding: raw\r\n\r\n",
             kVoxels);
  EXPECT_EQ(read_all(*open_slab_source(dir.file("ok.nrrd"), {})), kVoxels);
}

TEST(HostileNrrd, EndianMustBeLittleOrBig) {
  test_support::TempDir dir;
  write_file(dir.file("e.nrrd"),
             "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 1\nencoding: raw\nendian: middle\n\n", kVoxels);
  expect_open_error(dir.file("e.nrrd"), {"e.nrrd", "endian 'middle'"});
  write_file(dir.file("h.nrrd"), kHeader + "encoding: hex\n\n", kVoxels);
  expect_open_error(dir.file("h.nrrd"), {"h.nrrd", "unsupported NRRD encoding 'hex'"});
}

TEST(HostileNrrd, SpacingsMustBeFiniteAndPositive) {
  test_support::TempDir dir;
  for (const std::string spacings : {"-1 1 1", "0 1 1", "1 nan 1", "1 1 inf", "1 1", "1 1 1x"}) {
    write_file(dir.file("s.nrrd"), kHeader + "encoding: raw\nspacings: " + spacings + "\n\n", kVoxels);
    expect_open_error(dir.file("s.nrrd"), {"s.nrrd", "spacings '" + spacings + "'"});
  }
  for (const std::string directions :
       {"(0,0,0) (1,0,0) (0,1,0)", "(nan,0,0) (1,0,0) (0,1,0)", "(1,0,0) (0,1,0)", "(1e308,1e308,0) (1,0,0) (0,1,0)",
        "(1,0,0) none (0,1,0)", "(1,a,0) (1,0,0) (0,1,0)"}) {
    write_file(dir.file("d.nrrd"), kHeader + "encoding: raw\nspace directions: " + directions + "\n\n", kVoxels);
    expect_open_error(dir.file("d.nrrd"), {"d.nrrd", "space directions '" + directions + "'"});
  }
  // The component axis of a 4D scalar volume is not spatial: "nan" / "none" there is the spec's way.
  write_file(dir.file("4.nrrd"), "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 1 2 2 2\nspacings: nan 0.5 1 2\n"
                                 "encoding: raw\n\n", kVoxels);
  auto four = open_slab_source(dir.file("4.nrrd"), {});
  EXPECT_EQ(four->info().spacing.x, 0.5);
  EXPECT_EQ(four->info().spacing.z, 2.0);
  write_file(dir.file("4d.nrrd"), "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 1 2 2 2\n"
                                  "space directions: none (0, 3, 4) (1,0,0) (0,0,2)\nencoding: raw\n\n", kVoxels);
  EXPECT_EQ(open_slab_source(dir.file("4d.nrrd"), {})->info().spacing.x, 5.0);
}

TEST(HostileNrrd, NumbersAreReadWhole) {
  test_support::TempDir dir;
  const auto expect = [&](const std::string& field, const std::string& header_lines) {
    write_file(dir.file("n.nrrd"), header_lines + "\n", kVoxels);
    expect_open_error(dir.file("n.nrrd"), {"n.nrrd", field});
  };
  expect("sizes '10 abc 3'", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 10 abc 3\nencoding: raw\n");
  expect("sizes '2 2 2x'", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2x\nencoding: raw\n");
  expect("sizes '2 2 -2'", "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 -2\nencoding: raw\n");
  expect("dimension '3x'", "NRRD0004\ntype: uchar\ndimension: 3x\nsizes: 2 2 2\nencoding: raw\n");
  expect("dimension ''", "NRRD0004\ntype: uchar\nsizes: 2 2 2\nencoding: raw\n");
  expect("byte skip '12abc'", kHeader + "encoding: raw\nbyte skip: 12abc\n");
  expect("line skip '1x'", kHeader + "encoding: raw\nline skip: 1x\n");
  expect("line skip '-1'", kHeader + "encoding: raw\nline skip: -1\n");
  expect("byte skip '99999999999999999999'", kHeader + "encoding: raw\nbyte skip: 99999999999999999999\n");
  expect("sizes '2 2 2' has 3 values for dimension 4",
         "NRRD0004\ntype: uchar\ndimension: 4\nsizes: 2 2 2\nencoding: raw\n");
}

namespace {

// `data` as a whole gzip stream (header, deflate data, trailer), as "encoding: gzip" holds it.
std::string gzip(const std::vector<uint8_t>& data) {
  uLongf size = compressBound(uLong(data.size())) + 32;
  std::string out(size, '\0');
  z_stream z{};
  deflateInit2(&z, 9, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);  // 15 + 16: a gzip wrapper
  z.next_in = const_cast<Bytef*>(data.data());
  z.avail_in = uInt(data.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = uInt(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

}  // namespace

TEST(HostileNrrd, GzipDataThatCannotHoldTheVolumeOrIsNotGzip) {
  test_support::TempDir dir;
  // 65536^3 voxels from 30 compressed bytes: more than deflate's 1032:1 can give, refused up front.
  const std::string small = gzip(std::vector<uint8_t>(64));
  write_file(dir.file("big.nrrd"),
             "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 65536 65536 65536\nencoding: gzip\n\n" + small);
  expect_open_error(dir.file("big.nrrd"), {"big.nrrd", "truncated", "1032"});
  // zlib reads non-gzip data under 'encoding: gzip' as raw bytes ("transparent" mode).
  write_file(dir.file("raw.nrrd"), kHeader + "encoding: gzip\n\n", std::vector<uint8_t>(200, 'x'));
  expect_open_error(dir.file("raw.nrrd"), {"raw.nrrd", "gzip magic"});
  // A volume that does fit its data still reads.
  write_file(dir.file("ok.nrrd"), kHeader + "encoding: gzip\n\n" + gzip(kVoxels));
  EXPECT_EQ(read_all(*open_slab_source(dir.file("ok.nrrd"), {})), kVoxels);
}

TEST(HostileNrrd, LineSkipStopsAtTheEndAndAppliesToAttachedData) {
  test_support::TempDir dir;
  write_file(dir.file("d.raw"), "one line\n", kVoxels);
  write_file(dir.file("d.nhdr"), kHeader + "encoding: raw\ndata file: d.raw\nline skip: 9223372036854775807\n");
  expect_open_error(dir.file("d.nhdr"), {"d.nhdr", "line skip", "passes the end"});
  // Beyond the data's lines, with a byte skip after it: still the end of the file, not offset 0.
  write_file(dir.file("e.nhdr"), kHeader + "encoding: raw\ndata file: d.raw\nline skip: 5\nbyte skip: 1\n");
  expect_open_error(dir.file("e.nhdr"), {"e.nhdr", "line skip 5"});
  // The spec's line skip counts lines of the data file: after the blank line for attached data.
  write_file(dir.file("a.nrrd"), kHeader + "encoding: raw\nline skip: 2\n\njunk 1\njunk 2\n", kVoxels);
  EXPECT_EQ(read_all(*open_slab_source(dir.file("a.nrrd"), {})), kVoxels);
  write_file(dir.file("g.nrrd"), kHeader + "encoding: gzip\nline skip: 1\n\nVTK header\n" + gzip(kVoxels));
  EXPECT_EQ(read_all(*open_slab_source(dir.file("g.nrrd"), {})), kVoxels);
}

TEST(HostileNrrd, ByteSkipIsInTheDecompressedStreamForGzipAndInTheFileForRaw) {
  test_support::TempDir dir;
  std::vector<uint8_t> skipped = {9, 9, 9};
  skipped.insert(skipped.end(), kVoxels.begin(), kVoxels.end());
  write_file(dir.file("g.nrrd"), kHeader + "encoding: gzip\nbyte skip: 3\n\n" + gzip(skipped));
  EXPECT_EQ(read_all(*open_slab_source(dir.file("g.nrrd"), {})), kVoxels);
  write_file(dir.file("r.nrrd"), kHeader + "encoding: raw\nbyte skip: 3\n\n", skipped);
  EXPECT_EQ(read_all(*open_slab_source(dir.file("r.nrrd"), {})), kVoxels);
  // A gzip byte skip past the decompressed data is an error, not a read of the next bytes.
  write_file(dir.file("p.nrrd"), kHeader + "encoding: gzip\nbyte skip: 20\n\n" + gzip(skipped));
  expect_open_error(dir.file("p.nrrd"), {"p.nrrd", "gzip"});
  // byte skip -1: the data is the last bytes of the file (raw only).
  write_file(dir.file("t.raw"), "some other header of any length", kVoxels);
  write_file(dir.file("t.nhdr"), kHeader + "encoding: raw\ndata file: t.raw\nbyte skip: -1\n");
  EXPECT_EQ(read_all(*open_slab_source(dir.file("t.nhdr"), {})), kVoxels);
  write_file(dir.file("tg.nrrd"), kHeader + "encoding: gzip\nbyte skip: -1\n\n" + gzip(kVoxels));
  expect_open_error(dir.file("tg.nrrd"), {"tg.nrrd", "byte skip: -1", "raw encoding only"});
  write_file(dir.file("m2.nrrd"), kHeader + "encoding: raw\nbyte skip: -2\n\n", kVoxels);
  expect_open_error(dir.file("m2.nrrd"), {"m2.nrrd", "byte skip '-2'"});
}

TEST(HostileNrrd, DataFileMustBeARegularFile) {
  test_support::TempDir dir;
  write_file(dir.file("z.nhdr"), kHeader + "encoding: raw\ndata file: /dev/zero\n");
  expect_open_error(dir.file("z.nhdr"), {"z.nhdr", "/dev/zero", "not a regular file"});
  std::filesystem::create_directory(dir.file("sub"));
  write_file(dir.file("s.nhdr"), kHeader + "encoding: raw\ndata file: sub\n");
  expect_open_error(dir.file("s.nhdr"), {"s.nhdr", "sub", "not a regular file"});
  write_file(dir.file("g.nhdr"), kHeader + "encoding: gzip\ndata file: /dev/zero\n");
  expect_open_error(dir.file("g.nhdr"), {"g.nhdr", "not a regular file"});
  write_file(dir.file("x.nhdr"), kHeader + "encoding: raw\ndata file: missing.raw\n");
  expect_open_error(dir.file("x.nhdr"), {"x.nhdr", "missing.raw", "does not exist"});
}

TEST(HostileNrrd, FailedOpensCloseTheirFiles) {
  // Errors thrown after the data file is open (a constructor's, whose destructor does not run)
  // used to leave its descriptor, and a gzip stream's buffers, open.
  test_support::TempDir dir;
  write_file(dir.file("t.nrrd"), kHeader + "encoding: raw\n\nabc");
  write_file(dir.file("g.nrrd"), kHeader + "encoding: gzip\nbyte skip: 20\n\n" + gzip(kVoxels));
  write_file(dir.file("m.nrrd"), kHeader + "encoding: gzip\n\n", std::vector<uint8_t>(64, 'x'));
  const auto open_fds = [] {
    return std::distance(std::filesystem::directory_iterator("/proc/self/fd"), std::filesystem::directory_iterator{});
  };
  const auto before = open_fds();
  for (int i = 0; i < 20; ++i)
    for (const char* name : {"t.nrrd", "g.nrrd", "m.nrrd"}) EXPECT_THROW(open_slab_source(dir.file(name), {}), Error);
  EXPECT_EQ(open_fds(), before);
}

TEST(HostileRaw, DimsWhoseByteCountWrapsAreTooLarge) {
  test_support::TempDir dir;
  write_file(dir.file("empty.raw"), "");
  RawReadOptions o;
  o.dims = Dims{4194304, 2097152, 2097152};  // 2^64 bytes of uint8: 0 in 64 bits, an empty file's size
  o.type = VoxelType::UInt8;
  const std::string message = open_error(dir.file("empty.raw"), o);
  EXPECT_NE(message.find("empty.raw': 4194304x2097152x2097152 uint8 is too large"), std::string::npos) << message;
  try {
    read_raw_volume(dir.file("empty.raw"), o);
    ADD_FAILURE() << "read_raw_volume read 2^64 bytes from an empty file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("4194304x2097152x2097152 uint8 is too large"), std::string::npos) << e.what();
  }
}

TEST(HostileRaw, DirectoryOrDeviceIsNotARegularFile) {
  test_support::TempDir dir;
  RawReadOptions o;
  o.dims = Dims{2, 2, 2};
  o.type = VoxelType::UInt8;
  EXPECT_NE(open_error("/dev/zero", o).find("'/dev/zero' is not a regular file"), std::string::npos);
  for (const std::string& path : {std::string("/dev/zero"), dir.path().string()}) {
    try {
      open_raw_source(path, o);
      ADD_FAILURE() << "opened " << path;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("is not a regular file"), std::string::npos) << e.what();
    }
    try {
      read_raw_volume(path, o);
      ADD_FAILURE() << "read " << path;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("is not a regular file"), std::string::npos) << e.what();
    }
  }
  EXPECT_NE(open_error(dir.file("missing.raw"), o).find("does not exist"), std::string::npos);
}

namespace {

// A striped uint8 TIFF of `pages` pages of w x h (page z filled with z + 1), one strip a page.
void write_tiff(const std::string& path, uint32_t w, uint32_t h, uint32_t pages = 1,
                uint16_t compression = COMPRESSION_NONE) {
  TIFF* tif = TIFFOpen(path.c_str(), "w");
  ASSERT_NE(tif, nullptr);
  for (uint32_t z = 0; z < pages; ++z) {
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, w);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, h);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, uint16_t(8));
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(tif, TIFFTAG_COMPRESSION, compression);
    TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, h);
    std::vector<uint8_t> row(w, uint8_t(z + 1));
    for (uint32_t y = 0; y < h; ++y) TIFFWriteScanline(tif, row.data(), y, 0);
    TIFFWriteDirectory(tif);
  }
  TIFFClose(tif);
}

// Sets tags of the first IFD of a little-endian classic TIFF to one LONG value each: a small real
// file that claims to be huge.
void patch_tiff(const std::string& path, std::initializer_list<std::pair<uint16_t, uint32_t>> tags) {
  std::fstream f(path, std::ios::binary | std::ios::in | std::ios::out);
  std::vector<uint8_t> b{std::istreambuf_iterator<char>(f), {}};
  ASSERT_TRUE(b.size() > 8 && b[0] == 'I' && b[1] == 'I');
  const auto u16 = [&](size_t at) { return uint16_t(b[at] | b[at + 1] << 8); };
  uint32_t ifd = 0;
  std::memcpy(&ifd, &b[4], 4);
  for (uint16_t e = 0; e < u16(ifd); ++e) {
    const size_t at = ifd + 2 + 12 * size_t(e);
    for (const auto& [tag, value] : tags) {
      if (u16(at) != tag) continue;
      const uint16_t type = 4;  // LONG
      const uint32_t count = 1;
      std::memcpy(&b[at + 2], &type, 2);
      std::memcpy(&b[at + 4], &count, 4);
      std::memcpy(&b[at + 8], &value, 4);
    }
  }
  f.seekp(0);
  f.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

}  // namespace

TEST(HostileTiff, PageLargerThanItsStripsIsTruncated) {
  test_support::TempDir dir;
  // 4294967295 x 1 uint8 in a file of some 200 bytes: it used to size 4 GiB per slice of a slab.
  write_tiff(dir.file("wide.tif"), 16, 1);
  patch_tiff(dir.file("wide.tif"), {{TIFFTAG_IMAGEWIDTH, 4294967295u}});
  expect_open_error(dir.file("wide.tif"), {"wide.tif' page 0 is truncated"});
  // Compressed: 2^20 x 1024 (1 GiB) from a few dozen deflate bytes, more than 1032:1.
  ASSERT_TRUE(TIFFIsCODECConfigured(COMPRESSION_ADOBE_DEFLATE));
  write_tiff(dir.file("deflate.tif"), 16, 1, 1, COMPRESSION_ADOBE_DEFLATE);
  patch_tiff(dir.file("deflate.tif"),
             {{TIFFTAG_IMAGEWIDTH, 1u << 20}, {TIFFTAG_IMAGELENGTH, 1024}, {TIFFTAG_ROWSPERSTRIP, 1024}});
  expect_open_error(dir.file("deflate.tif"), {"deflate.tif' page 0 is truncated", "compression 8"});
  // Codecs without a proven ceiling (LZMA, JPEG, ...) are held to 65536:1, zstd to 32768:1: a
  // claimed 1 GiB page from a few dozen bytes is refused before anything is sized by it.
  for (uint16_t codec : {uint16_t(COMPRESSION_ZSTD), uint16_t(COMPRESSION_LZMA)}) {
    if (!TIFFIsCODECConfigured(codec)) continue;
    const std::string name = "codec" + std::to_string(codec) + ".tif";
    write_tiff(dir.file(name), 16, 1, 1, codec);
    patch_tiff(dir.file(name), {{TIFFTAG_IMAGEWIDTH, 1u << 20}, {TIFFTAG_IMAGELENGTH, 1024}, {TIFFTAG_ROWSPERSTRIP, 1024}});
    expect_open_error(dir.file(name), {name + "' page 0 is truncated", "compression " + std::to_string(codec)});
    // As written, it reads.
    write_tiff(dir.file("ok_" + name), 16, 4, 2, codec);
    EXPECT_EQ(read_all(*open_slab_source(dir.file("ok_" + name), {})).size(), 16u * 4 * 2);
  }
  // Over 4 GiB is refused whatever the strips say (the converter holds whole pages).
  write_tiff(dir.file("huge.tif"), 16, 1);
  patch_tiff(dir.file("huge.tif"),
             {{TIFFTAG_IMAGEWIDTH, 65536}, {TIFFTAG_IMAGELENGTH, 65537}, {TIFFTAG_ROWSPERSTRIP, 65537}});
  expect_open_error(dir.file("huge.tif"), {"huge.tif' page 0 is 65536x65537 uint8", "over 4 GiB"});
  // The files as written (before the patches) read.
  write_tiff(dir.file("ok.tif"), 16, 4, 2, COMPRESSION_ADOBE_DEFLATE);
  auto ok = open_slab_source(dir.file("ok.tif"), {});
  std::vector<uint8_t> want(16 * 4, 1);
  want.resize(16 * 4 * 2, 2);
  EXPECT_EQ(read_all(*ok), want);
}

TEST(HostileTiff, PagesAbove65535AreNotPage0) {
  // 65537 pages of 1x1 uint8, written by hand (libtiff links each new page from the first): page
  // 65536 reads 0xab, page 0 reads 1 and the others 2. uint16_t(65536) was page 0.
  const uint32_t pages = 65537, entries = 9, ifd_bytes = 2 + 12 * entries + 4, first_ifd = 12;
  std::vector<uint8_t> b(first_ifd + size_t(ifd_bytes) * pages);
  const auto put = [&](size_t at, uint32_t v, int n) { std::memcpy(&b[at], &v, size_t(n)); };
  b[0] = b[1] = 'I';
  put(2, 42, 2);
  put(4, first_ifd, 4);
  b[8] = 0xab, b[9] = 1, b[10] = 2;
  for (uint32_t k = 0; k < pages; ++k) {
    size_t at = first_ifd + size_t(ifd_bytes) * k;
    put(at, entries, 2);
    at += 2;
    const uint32_t strip = k == 65536 ? 8 : k == 0 ? 9 : 10;
    const uint32_t tags[entries][3] = {{256, 4, 1}, {257, 4, 1}, {258, 3, 8}, {259, 3, 1}, {262, 3, 1},
                                       {273, 4, strip}, {277, 3, 1}, {278, 4, 1}, {279, 4, 1}};
    for (const auto& t : tags) {
      put(at, t[0], 2), put(at + 2, t[1], 2), put(at + 4, 1, 4), put(at + 8, t[2], t[1] == 3 ? 2 : 4);
      at += 12;
    }
    put(at, k + 1 < pages ? first_ifd + ifd_bytes * (k + 1) : 0, 4);
  }
  test_support::TempDir dir;
  write_file(dir.file("many.tif"), "", b);
  auto s = open_slab_source(dir.file("many.tif"), {});
  ASSERT_EQ(s->info().dims, (Dims{1, 1, pages}));
  uint8_t last = 0, first[3] = {};
  s->read_slices(65536, 1, &last);
  EXPECT_EQ(last, 0xab);
  s->read_slices(0, 3, first);  // back to the start, then page after page
  EXPECT_EQ(first[0], 1);
  EXPECT_EQ(first[1], 2);
  EXPECT_EQ(first[2], 2);
  // All pages in order: each is the next directory (TIFFReadDirectory), about 0.5 s here; walking
  // from page 0 for each (TIFFSetDirectory) took 68 s, so 10 s is far from both.
  std::vector<uint8_t> all(pages);
  const auto t0 = std::chrono::steady_clock::now();
  s->read_slices(0, pages, all.data());
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
  EXPECT_EQ(all[0], 1);
  EXPECT_EQ(all[65535], 2);
  EXPECT_EQ(all[65536], 0xab);
}

TEST(HostileTiff, DirectoryOfMultiPageFilesIsRefused) {
  test_support::TempDir dir;
  std::filesystem::create_directory(dir.file("multi"));
  write_tiff(dir.file("multi/a.tif"), 4, 3, 2);
  write_tiff(dir.file("multi/b.tif"), 4, 3, 2);
  expect_open_error(dir.file("multi"), {"a.tif' has more than one page"});
  // A multi-page file after single-page ones: refused too, before the run (every slice is
  // checked when the stack is opened).
  std::filesystem::create_directory(dir.file("late"));
  write_tiff(dir.file("late/a.tif"), 4, 3);
  write_tiff(dir.file("late/b.tif"), 4, 3, 2);
  expect_open_error(dir.file("late"), {"b.tif' has more than one page"});
}
