#pragma once
// TIFF fixtures written with libtiff for the reader tests (test_tiff_formats.cpp,
// test_hostile_tiff.cpp), and how the tests read them back.
#include <gtest/gtest.h>
#include <tiffio.h>

#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

namespace sparsecast::tiff_fixture {

// How the pages of a fixture are laid out: tiles when tile_width > 0, else strips of rows_per_strip.
struct Layout {
  uint32_t tile_width = 0, tile_height = 0, rows_per_strip = 7;
  bool big = false;  // BigTIFF
  uint16_t compression = COMPRESSION_NONE;
};

inline DenseVolume noise(Dims dims, VoxelType type) { return test_support::synth(SynthShape::Noise, dims, type); }

inline void write_page(TIFF* tif, const DenseVolume& v, uint32_t z, const Layout& l, const std::string& description) {
  const uint32_t w = v.info.dims[0], h = v.info.dims[1];
  const size_t voxel = voxel_size(v.info.type), row = size_t(w) * voxel;
  const uint8_t* page = v.data.data() + row * h * z;
  TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, w);
  TIFFSetField(tif, TIFFTAG_IMAGELENGTH, h);
  TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, uint16_t(8 * voxel));
  TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
  TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, v.info.type == VoxelType::Float32 ? SAMPLEFORMAT_IEEEFP : SAMPLEFORMAT_UINT);
  TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
  TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
  TIFFSetField(tif, TIFFTAG_COMPRESSION, l.compression);
  if (!description.empty()) TIFFSetField(tif, TIFFTAG_IMAGEDESCRIPTION, description.c_str());
  if (l.tile_width) {
    TIFFSetField(tif, TIFFTAG_TILEWIDTH, l.tile_width);
    TIFFSetField(tif, TIFFTAG_TILELENGTH, l.tile_height);
    const size_t tile_row = l.tile_width * voxel;
    std::vector<uint8_t> tile(tile_row * l.tile_height);
    for (uint32_t y = 0; y < h; y += l.tile_height)
      for (uint32_t x = 0; x < w; x += l.tile_width) {
        std::fill(tile.begin(), tile.end(), 0xEE);  // padding the reader must clip away
        for (uint32_t r = 0; r < l.tile_height && y + r < h; ++r)
          std::memcpy(&tile[tile_row * r], page + row * (y + r) + x * voxel, std::min(l.tile_width, w - x) * voxel);
        ASSERT_GE(TIFFWriteEncodedTile(tif, TIFFComputeTile(tif, x, y, 0, 0), tile.data(), tmsize_t(tile.size())), 0);
      }
  } else {
    TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, l.rows_per_strip);
    for (uint32_t s = 0, y = 0; y < h; ++s, y += l.rows_per_strip)
      ASSERT_GE(TIFFWriteEncodedStrip(tif, s, const_cast<uint8_t*>(page + row * y),
                                      tmsize_t(row * std::min(l.rows_per_strip, h - y))), 0);
  }
  TIFFWriteDirectory(tif);
}

// One page per z slice of `v`; the first page carries `description`.
inline void write_tiff(const std::string& path, const DenseVolume& v, const Layout& l, const std::string& description = "") {
  TIFF* tif = TIFFOpen(path.c_str(), l.big ? "w8" : "w");
  ASSERT_NE(tif, nullptr);
  for (uint32_t z = 0; z < v.info.dims[2]; ++z) write_page(tif, v, z, l, z == 0 ? description : "");
  TIFFClose(tif);
}

inline std::vector<uint8_t> read_all(SlabSource& s) {
  std::vector<uint8_t> out(s.info().byte_size());
  s.read_slices(0, s.info().dims[2], out.data());
  return out;
}

// The message of the Error that opening (and reading all of) `path` throws; a failure if none.
inline std::string error_of(const std::string& path, const RawReadOptions& options = {}) {
  try {
    auto s = open_slab_source(path, options);
    read_all(*s);
    ADD_FAILURE() << path << " was read as " << format_dims(s->info().dims);
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << "not one line: " << message;
    return message;
  }
  return "";
}

inline void expect_has(const std::string& message, std::initializer_list<std::string> parts) {
  for (const std::string& p : parts)
    EXPECT_NE(message.find(p), std::string::npos) << "'" << p << "' not in: " << message;
}

}  // namespace sparsecast::tiff_fixture
