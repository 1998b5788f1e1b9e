#pragma once
// One TIFF page at a time (tiff_source.cpp builds volumes of them): its format, the checks that
// its strips or tiles can hold it, and a bounded decode of any rows of it, as kept.
#include <tiffio.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "util/error.hpp"
#include "core/volume.hpp"
#include "io/sample_format.hpp"

namespace sparsecast::tiff {

// Closes the TIFF on every path out, exceptions included (the fuzzer found the leak without it).
struct Closer {
  void operator()(TIFF* t) const { TIFFClose(t); }
};
using Handle = std::unique_ptr<TIFF, Closer>;

// Opens `file` for reading, libtiff's messages kept for last_message(); throws Error.
Handle open(const std::string& file);
// libtiff's last error on this thread ("" if none since the last call), for error texts.
std::string last_message();

struct PageFormat {
  uint32_t width = 0, height = 0;
  SampleType sample = SampleType::U8;  // as stored (libtiff gives native byte order)
  VoxelType type = VoxelType::UInt8;   // as kept: voxel_type_for(sample)
  size_t sample_bytes() const { return sample_size(sample); }
  uint32_t tile_width = 0, tile_height = 0;  // 0 for a striped page
  uint32_t rows_per_strip = 0;               // striped pages
  uint16_t compression = COMPRESSION_NONE;
  size_t kept_page_bytes() const { return size_t(width) * height * voxel_size(type); }
};

// The current page's format; throws Error naming `what` for what the reader does not take.
PageFormat read_format(TIFF* tif, const std::string& what);

// A page (or its IFD) that passes the end of the file: what `convert --allow-truncated` may stop at.
class Truncated : public Error {
 public:
  using Error::Error;
};

// Refuses a page whose decoded bytes could not come from its strips (or tiles), or whose strips
// pass the end of the file (Truncated), before any memory is sized by it.
void check_page_bytes(TIFF* tif, const PageFormat& f, const std::string& what);

// Decodes rows of the current page of one TIFF handle, converted to f.type. Keeps the two strips
// or rows of tiles it decoded last (the next band of rows usually starts in them), so memory is
// two such pieces (each at most kMaxPieceRowBytes, else rows are decoded one by one or tile by
// tile), never the page. Every deflate or zstd strip and tile is checked to end where it should.
class PageRows {
 public:
  // The page changed (or another file): forgets what was decoded.
  void reset(const PageFormat& f, const std::string& what);
  // Rows [y, y + rows) into dst (rows * width voxels, as kept); throws Error naming the page
  // and the strip or tile.
  void read(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst);

  // A piece (strip, or row of tiles) in parts that threads may decode at once, each through a
  // handle of its own at this page: part `part` (a tile column; a strip is one part) of piece
  // `index` into `piece`, which holds the piece's rows as stored, stored_row() bytes apart.
  uint32_t piece_rows() const { return piece_rows_; }
  size_t stored_row() const { return row_; }
  uint32_t parts() const { return f_.tile_width ? uint32_t((uint64_t(f_.width) + f_.tile_width - 1) / f_.tile_width) : 1; }
  void decode_part(TIFF* tif, uint32_t index, uint32_t part, uint8_t* piece);

 private:
  void read_strip_rows(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst);
  void read_tile_rows(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst);
  const uint8_t* decode_piece_row(TIFF* tif, uint32_t index);
  bool kept(uint32_t index) const;
  void decode_tile(TIFF* tif, uint32_t x, uint32_t y);
  void verify_piece(TIFF* tif, uint32_t index);
  void keep(const uint8_t* stored, size_t count, uint8_t* dst) const;

  PageFormat f_;
  std::string what_;
  size_t row_ = 0;                 // stored bytes per row
  uint32_t piece_rows_ = 0;        // rows per strip or per row of tiles
  std::vector<uint8_t> pieces_[2];  // the strips or rows of tiles last decoded (stored samples)
  int64_t piece_index_[2] = {-1, -1};  // their indexes (strip, or row of tiles), -1 for none
  int last_used_ = 0;
  uint64_t next_row_ = UINT64_MAX; // the row TIFFReadScanline decodes next without a restart
  std::vector<uint8_t> tile_, line_;
};

// A piece row (a strip, or a row of tiles across the page) above this is not kept whole.
constexpr uint64_t kMaxPieceRowBytes = uint64_t(64) << 20;

}  // namespace sparsecast::tiff
