// NRRD and TIFF slab sources against data the test writes itself and the shared originals.
#include <gtest/gtest.h>
#include <tiffio.h>
#include <zlib.h>

#include <fstream>

#include "util/error.hpp"
#include "core/synth.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

namespace {

std::vector<uint8_t> read_all(SlabSource& s) {
  std::vector<uint8_t> out(s.info().byte_size());
  const size_t slice = out.size() / s.info().dims[2];
  for (uint32_t z = 0; z < s.info().dims[2]; z += 3) {
    const uint32_t n = std::min(3u, s.info().dims[2] - z);
    s.read_slices(z, n, out.data() + slice * z);
  }
  return out;
}

std::vector<uint8_t> slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

DenseVolume noise(Dims dims, VoxelType type) { return test_support::synth(SynthShape::Noise, dims, type); }

// What the converter's band tasks read (read_rows): rows [y, y + rows) of slices [z, z + count)
// must equal those rows of the volume, for a source that reads rows.
void expect_rows_match(SlabSource& s, const DenseVolume& v, uint32_t z, uint32_t count, uint32_t y, uint32_t rows) {
  ASSERT_TRUE(s.reads_rows());
  const size_t row = size_t(v.info.dims[0]) * voxel_size(v.info.type), slice = row * v.info.dims[1];
  std::vector<uint8_t> got(row * rows * count), want;
  s.read_rows(z, count, y, rows, got.data());
  for (uint32_t k = 0; k < count; ++k)
    want.insert(want.end(), v.data.begin() + std::ptrdiff_t(slice * (z + k) + row * y),
                v.data.begin() + std::ptrdiff_t(slice * (z + k) + row * (y + rows)));
  EXPECT_EQ(got, want) << s.description();
}

}  // namespace

TEST(Nrrd, AttachedRawGzipAndDetachedBigEndian) {
  test_support::TempDir dir;
  const DenseVolume v = noise({21, 17, 9}, VoxelType::UInt16);
  const std::string header = "NRRD0004\n# comment\ntype: unsigned short\ndimension: 3\nsizes: 21 17 9\n"
                             "spacings: 0.5 0.5 2\n";
  {  // attached raw
    std::ofstream out(dir.file("a.nrrd"), std::ios::binary);
    out << header << "encoding: raw\nendian: little\n\n";
    out.write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  }
  auto a = open_slab_source(dir.file("a.nrrd"), {});
  EXPECT_EQ(a->info().dims, v.info.dims);
  EXPECT_EQ(a->info().type, VoxelType::UInt16);
  EXPECT_EQ(a->info().spacing.z, 2.0);
  EXPECT_EQ(read_all(*a), v.data);
  {  // attached gzip
    std::ofstream(dir.file("g.nrrd"), std::ios::binary) << header << "encoding: gzip\n\n";
    gzFile gz = gzopen(dir.file("g.nrrd").c_str(), "ab");
    gzwrite(gz, v.data.data(), unsigned(v.data.size()));
    gzclose(gz);
  }
  auto g = open_slab_source(dir.file("g.nrrd"), {});
  EXPECT_EQ(read_all(*g), v.data);
  EXPECT_FALSE(g->reads_rows());  // gzip: front to back only
  expect_rows_match(*a, v, 2, 3, 4, 5);
  {  // detached, big-endian, with space directions
    std::vector<uint8_t> swapped = v.data;
    for (size_t i = 0; i < swapped.size(); i += 2) std::swap(swapped[i], swapped[i + 1]);
    std::ofstream(dir.file("d.raw"), std::ios::binary).write(reinterpret_cast<const char*>(swapped.data()),
                                                             std::streamsize(swapped.size()));
    std::ofstream(dir.file("d.nhdr")) << "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 21 17 9\nendian: big\n"
                                         "encoding: raw\nspace directions: (0,3,4) (1,0,0) (0,0,2)\ndata file: d.raw\n";
  }
  auto d = open_slab_source(dir.file("d.nhdr"), {});
  EXPECT_EQ(d->info().spacing.x, 5.0);
  EXPECT_EQ(read_all(*d), v.data);
  expect_rows_match(*d, v, 0, 9, 16, 1);  // byte-swapped too
  expect_rows_match(*d, v, 7, 2, 0, 17);
}

TEST(Nrrd, UnsupportedOrTruncatedIsAClearError) {
  test_support::TempDir dir;
  const auto expect_error = [&](const std::string& text, const std::string& message) {
    std::ofstream(dir.file("x.nrrd"), std::ios::binary) << text;
    try {
      auto s = open_slab_source(dir.file("x.nrrd"), {});
      std::vector<uint8_t> buf(s->info().byte_size());
      s->read_slices(0, s->info().dims[2], buf.data());
      FAIL() << "no error for " << message;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(message), std::string::npos) << e.what();
    }
  };
  expect_error("NRRD0004\ntype: double\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n", "unsupported NRRD type");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: bzip2\n\n", "unsupported NRRD encoding");
  expect_error("NRRD0004\ntype: uchar\ndimension: 2\nsizes: 2 2\nencoding: raw\n\n", "only 3D");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\nabc", "truncated");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n\nnot gzip at all", "gzip");
}

TEST(Tiff, MultiPageAndDirectoryOfSlices) {
  test_support::TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    const DenseVolume v = noise({19, 13, 5}, type);
    const size_t slice = v.data.size() / 5;
    const uint16_t bits = uint16_t(8 * voxel_size(type));
    const uint16_t format = type == VoxelType::Float32 ? SAMPLEFORMAT_IEEEFP
                            : type == VoxelType::Int16 ? SAMPLEFORMAT_INT : SAMPLEFORMAT_UINT;
    const auto write_page = [&](TIFF* tif, uint32_t z) {
      TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, 19u);
      TIFFSetField(tif, TIFFTAG_IMAGELENGTH, 13u);
      TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, bits);
      TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
      TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, format);
      TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
      TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
      TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 4u);
      for (uint32_t y = 0; y < 13; ++y)
        TIFFWriteScanline(tif, const_cast<uint8_t*>(&v.data[slice * z + y * 19 * voxel_size(type)]), y, 0);
      TIFFWriteDirectory(tif);
    };
    const std::string multi = dir.file("m" + std::to_string(int(type)) + ".tif");
    TIFF* tif = TIFFOpen(multi.c_str(), "w");
    for (uint32_t z = 0; z < 5; ++z) write_page(tif, z);
    TIFFClose(tif);
    auto m = open_slab_source(multi, {});
    EXPECT_EQ(m->info().dims, v.info.dims);
    EXPECT_EQ(m->info().type, type);
    EXPECT_EQ(read_all(*m), v.data);
    const std::string stack = dir.file("stack" + std::to_string(int(type)));
    std::filesystem::create_directory(stack);
    for (uint32_t z = 0; z < 5; ++z) {
      TIFF* one = TIFFOpen((stack + "/slice" + std::to_string(z) + ".tif").c_str(), "w");
      write_page(one, z);
      TIFFClose(one);
    }
    auto s = open_slab_source(stack, {});
    EXPECT_EQ(read_all(*s), v.data);
  }
  std::ofstream(dir.file("rgb.tif"), std::ios::binary) << "II*";
  EXPECT_THROW(open_slab_source(dir.file("rgb.tif"), {}), Error);
  std::filesystem::create_directory(dir.file("empty"));
  EXPECT_THROW(open_slab_source(dir.file("empty"), {}), Error);
}

TEST(SharedOriginals, TiffAndNrrdMatchTheirRawCopies) {
  const std::string root = std::string(SPARSECAST_SOURCE_DIR) + "/../shared/data";
  if (!std::filesystem::exists(root)) GTEST_SKIP() << "shared data not found at " << root;
  auto bead = open_slab_source(root + "/bian_bead_confocal/Bead_Image1_crop.tif", {});
  EXPECT_EQ(read_all(*bead), slurp(root + "/bian_bead_confocal/bian_bead_confocal_150x150x41_uint8.raw"));
  auto banana = open_slab_source(root + "/bian_banana_mri/banana", {});
  EXPECT_EQ(read_all(*banana), slurp(root + "/bian_banana_mri/bian_banana_mri_384x384x25_uint16.raw"));
  auto flair = open_slab_source(root + "/niivue_flair_nrrd_mri/FLAIR.nrrd", {});
  EXPECT_EQ(flair->info().dims, (Dims{124, 160, 140}));
  EXPECT_NEAR(flair->info().spacing.x, 1.0, 1e-6);
}
