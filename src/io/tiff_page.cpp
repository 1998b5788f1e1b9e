// One TIFF page: format, size checks and a bounded decode of its rows (tiff_page.hpp).
#include "io/tiff_page.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cstdarg>
#include <cstdio>
#include <cstring>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast::tiff {
namespace {

// The converter may hold a slab of whole pages in memory, so one page may not be larger than
// this, whatever its strips claim: a page is one z slice, and 4 GiB is a 65536 x 32768 uint16 slice.
constexpr uint64_t kMaxPageBytes = uint64_t(4) << 30;
// A tile is decoded into a buffer of its own, so a tile may be as large as the page or this,
// whatever its tags claim: writers use up to 1024x1024 tiles, also on small pages.
constexpr uint64_t kMaxTileBytes = uint64_t(16) << 20;

// libtiff's last error on this thread; its warnings (unknown ImageJ tags and the like) are dropped.
thread_local std::string t_message;
void keep_message(const char* module, const char* format, va_list args) {
  char text[512];
  std::vsnprintf(text, sizeof text, format, args);
  t_message = module && *module ? std::string(module) + ": " + text : std::string(text);
  std::replace(t_message.begin(), t_message.end(), '\n', ' ');  // one line
}
void quiet(const char*, const char*, va_list) {}

std::string with_message(const std::string& text) {
  const std::string m = last_message();
  return m.empty() ? text : text + " (libtiff: " + m + ")";
}

// The most bytes that `stored` bytes of a codec can decode to: deflate at most 1032:1 (zlib's
// FAQ); LZW at most one table string (< 4096 bytes) per code of at least 9 bits, so under 3641:1
// (4096 is safe); PackBits at most 128 bytes per 2-byte run, 64:1; zstd at most a 128 KiB block per
// 4-byte RLE block, 32768:1. Every other codec (LZMA, JPEG, WebP, ...) but LERC is held to 65536:1,
// beyond what they reach on real images (LZMA's ceiling is about 7000:1): without any bound a
// 200-byte file claiming 65536x32768 pages made the converter size a 128 GiB slab.
uint64_t max_decoded(uint16_t compression, uint64_t stored) {
  uint64_t ratio = 65536;
  switch (compression) {
    case COMPRESSION_NONE: ratio = 1; break;
    case COMPRESSION_ADOBE_DEFLATE:
    case COMPRESSION_DEFLATE: ratio = 1032; break;
    case COMPRESSION_LZW: ratio = 4096; break;
    case COMPRESSION_PACKBITS: ratio = 64; break;
    case COMPRESSION_ZSTD: ratio = 32768; break;
    // LERC stores a constant tile (a nodata page) in a few dozen bytes whatever its size: no
    // ratio holds, so only the 4 GiB page limit bounds it.
    case COMPRESSION_LERC: return UINT64_MAX;
    default: break;
  }
  return stored > UINT64_MAX / ratio ? UINT64_MAX : stored * ratio;
}

// Refuses tiles larger than both the page and kMaxTileBytes before a buffer is sized by them.
void check_tile_size(const PageFormat& f, uint64_t page, const std::string& what) {
  const uint64_t tile = checked::mul(checked::mul(f.tile_width, f.tile_height, what + ": TIFF tile"),
                                     f.sample_bytes(), what + ": TIFF tile");
  if (tile > std::max(page, kMaxTileBytes))
    throw Error(what + " has " + std::to_string(f.tile_width) + "x" + std::to_string(f.tile_height) +
                " tiles, larger than the page and than 16 MiB");
}

// Counts what a deflate (zlib) or zstd stream of `bytes` at `offset` in `fd` decodes to, reading
// and decoding 256 KiB at a time, and stops as soon as that passes `limit`: libtiff decodes a
// strip or tile only up to its size and drops the rest unseen, so a stream that goes on is found
// only here. Returns the count (at most limit + 1 chunk); a stream that is corrupt or ends early
// stops the count (libtiff's decode of the piece judged those bytes already).
uint64_t decoded_length(int fd, uint64_t offset, uint64_t bytes, bool zstd, uint64_t limit) {
  constexpr size_t kChunk = size_t(256) << 10;
  // Kept per thread: buffers this size are mmapped by malloc, and faulting in fresh ones for each
  // strip cost 1.4 ms a strip, three times the decode (a 64 MiB deflate TIFF: 1.7 s, against 0.55 s).
  thread_local std::vector<uint8_t> in(kChunk), out(kChunk);
  uint64_t total = 0, done = 0;
  size_t have = 0, used = 0;  // the chunk in `in`, and how much of it the codec took
  auto refill = [&] {
    if (used < have || done >= bytes) return;
    const ssize_t got = ::pread(fd, in.data(), size_t(std::min<uint64_t>(kChunk, bytes - done)), off_t(offset + done));
    have = got > 0 ? size_t(got) : 0;
    used = 0;
    done = got > 0 ? done + have : bytes;  // a read error ends the stream
  };
  // Each step decodes into a fresh `out` until the stream ends, fails, makes no progress or
  // passes `limit`; a step with no new input still drains what the codec holds (a strip of
  // zeros decodes from one chunk to many outputs).
  if (zstd) {
    thread_local std::unique_ptr<ZSTD_DStream, size_t (*)(ZSTD_DStream*)> ds(ZSTD_createDStream(), ZSTD_freeDStream);
    if (ds) ZSTD_initDStream(ds.get());  // a new frame, whatever the last call left
    while (ds && total <= limit) {
      refill();
      ZSTD_inBuffer src{in.data(), have, used};
      ZSTD_outBuffer dst{out.data(), out.size(), 0};
      const size_t r = ZSTD_decompressStream(ds.get(), &dst, &src);
      if (ZSTD_isError(r)) break;
      used = src.pos;
      total += dst.pos;
      if (dst.pos == 0 && used == have && done >= bytes) break;  // all input taken, nothing held
    }
    return total;
  }
  z_stream z{};
  if (inflateInit(&z) != Z_OK) return 0;
  while (total <= limit) {
    refill();
    z.next_in = in.data() + used;
    z.avail_in = uInt(have - used);
    z.next_out = out.data();
    z.avail_out = uInt(out.size());
    const int r = inflate(&z, Z_NO_FLUSH);
    used = have - z.avail_in;
    total += out.size() - z.avail_out;
    if (r != Z_OK) break;  // the end of the stream, an error, or no progress (Z_BUF_ERROR)
  }
  inflateEnd(&z);
  return total;
}

// Whether a file with a TIFF or BigTIFF header has its first IFD's entry count past its end (what
// a file cut inside its first page looks like, where libtiff says only that the IFD failed).
bool first_ifd_past_end(int fd) {
  uint8_t h[16] = {};
  struct stat st {};
  if (::fstat(fd, &st) != 0 || ::pread(fd, h, sizeof h, 0) < 8) return false;
  const bool be = h[0] == 'M' && h[1] == 'M';
  if (!be && !(h[0] == 'I' && h[1] == 'I')) return false;
  auto get = [&](int at, int bytes) {
    uint64_t v = 0;
    for (int i = 0; i < bytes; ++i) v |= uint64_t(h[at + (be ? bytes - 1 - i : i)]) << (8 * i);
    return v;
  };
  const uint64_t version = get(2, 2);
  if (version != 42 && version != 43) return false;
  const uint64_t first = version == 42 ? get(4, 4) : get(8, 8);
  return first != 0 && !checked::within(first, version == 42 ? 2 : 8, uint64_t(st.st_size));
}

}  // namespace

std::string last_message() {
  std::string m;
  m.swap(t_message);
  return m;
}

Handle open(const std::string& file) {
  TIFFSetWarningHandler(quiet);
  TIFFSetErrorHandler(keep_message);
  // Our own open: its errno names what is wrong (a symlink loop, a permission) where libtiff
  // says only "cannot open". libtiff closes the descriptor with the TIFF, not when it fails.
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error("cannot open '" + file + "': " + std::strerror(errno));
  last_message();
  // "m": no memory mapping. libtiff maps the whole file by default, and every page of the map
  // that decoding touches counts as resident: a 4.6 GB BigTIFF converted with 4.8 GB peak RSS
  // (reads through a file descriptor: 0.3 GB, at the same speed).
  TIFF* tif = TIFFFdOpen(fd, file.c_str(), "rm");
  if (!tif) {
    const std::string why = last_message();
    const bool cut = first_ifd_past_end(fd);
    ::close(fd);
    if (cut) throw Truncated("'" + file + "' page 0 is truncated: its IFD passes the end of the file");
    throw Error("'" + file + "' is not a readable TIFF" + (why.empty() ? "" : " (libtiff: " + why + ")"));
  }
  return Handle(tif);
}

PageFormat read_format(TIFF* tif, const std::string& what) {
  uint32_t w = 0, h = 0;
  uint16_t bits = 0, samples = 1, format = SAMPLEFORMAT_UINT, planar = PLANARCONFIG_CONTIG;
  TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &w);
  TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &h);
  TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bits);
  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &samples);
  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &format);
  TIFFGetFieldDefaulted(tif, TIFFTAG_PLANARCONFIG, &planar);
  if (w == 0 || h == 0) throw Error(what + ": TIFF page without a size");
  if (samples != 1) throw Error(what + ": unsupported TIFF with " + std::to_string(samples) + " samples per pixel (scalar only)");
  if (planar != PLANARCONFIG_CONTIG)
    throw Error(what + ": unsupported TIFF planar configuration " + std::to_string(planar) + " (contiguous only)");
  PageFormat f{w, h};
  if (TIFFIsTiled(tif)) {
    TIFFGetField(tif, TIFFTAG_TILEWIDTH, &f.tile_width);
    TIFFGetField(tif, TIFFTAG_TILELENGTH, &f.tile_height);
    if (f.tile_width == 0 || f.tile_height == 0) throw Error(what + ": tiled TIFF page without a tile size");
  } else {
    f.rows_per_strip = h;
    TIFFGetFieldDefaulted(tif, TIFFTAG_ROWSPERSTRIP, &f.rows_per_strip);
    f.rows_per_strip = std::clamp(f.rows_per_strip, 1u, h);
  }
  TIFFGetFieldDefaulted(tif, TIFFTAG_COMPRESSION, &f.compression);
  const bool uint = format == SAMPLEFORMAT_UINT, sint = format == SAMPLEFORMAT_INT, fp = format == SAMPLEFORMAT_IEEEFP;
  if (bits == 8 && uint) f.sample = SampleType::U8;
  else if (bits == 8 && sint) f.sample = SampleType::I8;
  else if (bits == 16 && uint) f.sample = SampleType::U16;
  else if (bits == 16 && sint) f.sample = SampleType::I16;
  else if (bits == 32 && uint) f.sample = SampleType::U32;
  else if (bits == 32 && sint) f.sample = SampleType::I32;
  else if (bits == 32 && fp) f.sample = SampleType::F32;
  else if (bits == 64 && fp) f.sample = SampleType::F64;
  else throw Error(what + ": unsupported TIFF sample type (" + std::to_string(bits) + "-bit, format " +
                   std::to_string(format) + "); 8/16/32-bit integers and 32/64-bit floats are");
  f.type = voxel_type_for(f.sample);
  return f;
}

// Every strip must lie inside the file; uncompressed strips must hold rows * scanline bytes, and
// compressed ones must be able to decode to them (see max_decoded). A 4294967295-pixel-wide page
// in a 300-byte file used to take 4 GiB per slice of a slab.
void check_page_bytes(TIFF* tif, const PageFormat& f, const std::string& what) {
  // The page as kept (a float64 page is kept as float32, an int8 one as int16): the larger of
  // the stored and the kept bytes is what the reader holds.
  const uint64_t row = checked::mul(f.width, std::max(f.sample_bytes(), voxel_size(f.type)), what + ": TIFF row");
  const uint64_t page = checked::mul(row, f.height, what + ": TIFF page");
  const uint64_t stored_page = checked::mul(checked::mul(f.width, f.sample_bytes(), what), f.height, what);
  if (page > kMaxPageBytes)
    throw Error(what + " is " + std::to_string(f.width) + "x" + std::to_string(f.height) + " " +
                std::string(voxel_type_name(f.type)) + ", " + std::to_string(page) +
                " bytes: pages over 4 GiB are refused, since the converter may hold whole pages in memory");
  const uint64_t file_size = TIFFGetSizeProc(tif)(TIFFClientdata(tif));
  const bool tiled = f.tile_width != 0;
  if (tiled) check_tile_size(f, page, what);
  const char* piece = tiled ? "tile " : "strip ";
  uint64_t stored = 0;
  const uint32_t pieces = tiled ? TIFFNumberOfTiles(tif) : TIFFNumberOfStrips(tif);
  if (pieces == 0) throw Error(what + " has no " + (tiled ? "tiles" : "strips"));
  if (!tiled && pieces != checked::ceil_div(f.height, f.rows_per_strip))
    throw Error(what + ": " + std::to_string(pieces) + " strips for " + std::to_string(f.height) + " rows of " +
                std::to_string(f.rows_per_strip));
  for (uint32_t s = 0; s < pieces; ++s) {
    const uint64_t offset = TIFFGetStrileOffset(tif, s), bytes = TIFFGetStrileByteCount(tif, s);
    if (!checked::within(offset, bytes, file_size))
      throw Truncated(what + " is truncated: " + piece + std::to_string(s) + " (" + std::to_string(bytes) +
                  " bytes at offset " + std::to_string(offset) + ") passes the end of the file (" +
                  std::to_string(file_size) + " bytes)");
    stored += bytes;  // cannot wrap: each strip or tile lies inside the file
  }
  const uint64_t most = max_decoded(f.compression, stored);
  if (most < stored_page)
    throw Error(what + " is truncated: its " + (tiled ? "tiles" : "strips") + " hold " + std::to_string(stored) +
                " bytes" +
                (f.compression == COMPRESSION_NONE ? std::string()
                                                   : " of compression " + std::to_string(f.compression) +
                                                         ", which decode to at most " + std::to_string(most)) +
                ", too few for " + std::to_string(f.width) + "x" + std::to_string(f.height) + " " +
                std::string(sample_type_name(f.sample)) + " (" + std::to_string(stored_page) + " bytes)");
}

void PageRows::reset(const PageFormat& f, const std::string& what) {
  f_ = f;
  what_ = what;
  row_ = size_t(f.width) * f.sample_bytes();
  piece_rows_ = f.tile_width ? f.tile_height : f.rows_per_strip;
  piece_index_[0] = piece_index_[1] = -1;
  next_row_ = UINT64_MAX;
}

void PageRows::read(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst) {
  if (uint64_t(y) + rows > f_.height) throw Error("internal error: rows past the end of " + what_);
  if (size_t(TIFFScanlineSize(tif)) != row_) throw Error(what_ + ": unexpected TIFF scanline size");
  if (f_.tile_width) read_tile_rows(tif, y, rows, dst);
  else read_strip_rows(tif, y, rows, dst);
}

void PageRows::keep(const uint8_t* stored, size_t count, uint8_t* dst) const {
  convert_samples({f_.sample, false}, stored, count, dst);  // in place where sizes agree
}

// A strip may decode to a whole strip of rows (writers that pad the last strip do), a tile to
// the whole tile; a stream that goes on past that is data this reader and tifffile would read
// differently (libtiff drops the rest), so it is refused.
void PageRows::verify_piece(TIFF* tif, uint32_t index) {
  const uint64_t decoded = f_.tile_width ? uint64_t(f_.tile_width) * f_.tile_height * f_.sample_bytes()
                                         : uint64_t(piece_rows_) * row_;
  const bool zstd = f_.compression == COMPRESSION_ZSTD;
  if (!zstd && f_.compression != COMPRESSION_ADOBE_DEFLATE && f_.compression != COMPRESSION_DEFLATE) return;
  const uint64_t got = decoded_length(TIFFFileno(tif), TIFFGetStrileOffset(tif, index),
                                      TIFFGetStrileByteCount(tif, index), zstd, decoded);
  if (got > decoded)
    throw Error(what_ + ": " + (f_.tile_width ? "tile " : "strip ") + std::to_string(index) + " decodes to more than its " +
                std::to_string(decoded) + " bytes (" + (zstd ? "zstd" : "deflate") + " data past its size)");
}

void PageRows::read_strip_rows(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst) {
  const size_t kept_row = size_t(f_.width) * voxel_size(f_.type);
  const bool in_place = f_.sample_bytes() == voxel_size(f_.type);
  const bool by_row = uint64_t(row_) * piece_rows_ > kMaxPieceRowBytes;
  // 64-bit rows: r + piece_rows_ can pass 2^32 for a tall page.
  for (uint64_t r = y, end = uint64_t(y) + rows; r < end;) {
    const uint32_t s = uint32_t(r / piece_rows_);
    const uint64_t s0 = uint64_t(s) * piece_rows_, s_rows = std::min<uint64_t>(piece_rows_, f_.height - s0);
    const uint64_t take = std::min(end, s0 + s_rows) - r;
    uint8_t* out = dst + size_t(r - y) * kept_row;
    if (by_row) {  // a strip too large to keep: libtiff decodes it row by row, reading in chunks
      line_.resize(row_);
      // Codecs cannot seek (libtiff: "does not support random access"): the rows before r are
      // decoded and dropped, from where this handle stands in the strip, else from its start.
      for (uint64_t q = next_row_ >= s0 && next_row_ <= r ? next_row_ : s0; q <= r; ++q)
        if (TIFFReadScanline(tif, line_.data(), uint32_t(q), 0) < 0) {
          next_row_ = UINT64_MAX;
          throw Error(with_message(what_ + ": TIFF data is truncated or corrupt in strip " + std::to_string(s) +
                                   " (row " + std::to_string(q) + ")"));
        }
      next_row_ = r + 1;
      keep(line_.data(), f_.width, out);
      if (r + 1 == s0 + s_rows) verify_piece(tif, s);  // once, with the strip's last row
      ++r;
      continue;
    }
    if (in_place && r == s0 && take == s_rows && !kept(s)) {
      // A whole strip inside the rows asked for decodes straight into them.
      const tmsize_t bytes = tmsize_t(s_rows * row_);
      if (TIFFReadEncodedStrip(tif, s, out, bytes) != bytes)
        throw Error(with_message(what_ + ": TIFF data is truncated or corrupt in strip " + std::to_string(s) +
                                 " (rows from " + std::to_string(s0) + ")"));
      verify_piece(tif, s);
      keep(out, size_t(take) * f_.width, out);
    } else {
      keep(decode_piece_row(tif, s) + size_t(r - s0) * row_, size_t(take) * f_.width, out);
    }
    r += take;
  }
}

void PageRows::read_tile_rows(TIFF* tif, uint32_t y, uint32_t rows, uint8_t* dst) {
  const size_t voxel = f_.sample_bytes(), kept_row = size_t(f_.width) * voxel_size(f_.type);
  const size_t tile_row = size_t(f_.tile_width) * voxel;
  if (size_t(TIFFTileSize(tif)) != tile_row * f_.tile_height) throw Error(what_ + ": unexpected TIFF tile size");
  const bool keep_row = uint64_t(row_) * piece_rows_ <= kMaxPieceRowBytes;
  for (uint64_t r = y, end = uint64_t(y) + rows; r < end;) {
    const uint32_t t = uint32_t(r / piece_rows_);
    const uint64_t t0 = uint64_t(t) * piece_rows_, t_rows = std::min<uint64_t>(piece_rows_, f_.height - t0);
    const uint64_t take = std::min(end, t0 + t_rows) - r;
    uint8_t* out = dst + size_t(r - y) * kept_row;
    if (keep_row) {
      keep(decode_piece_row(tif, t) + size_t(r - t0) * row_, size_t(take) * f_.width, out);
    } else {  // a row of tiles too large to keep: each tile again for each band of rows in it
      line_.resize(row_ * take);
      // 64-bit counters: x + tile width can pass 2^32 (a page 2^32 - 1 wide with 2^31-wide tiles).
      for (uint64_t x = 0; x < f_.width; x += f_.tile_width) {
        decode_tile(tif, uint32_t(x), uint32_t(t0));
        const size_t width = size_t(std::min<uint64_t>(f_.tile_width, f_.width - x)) * voxel;
        for (uint64_t k = 0; k < take; ++k)
          std::memcpy(line_.data() + row_ * k + size_t(x) * voxel, tile_.data() + tile_row * (r - t0 + k), width);
      }
      keep(line_.data(), size_t(take) * f_.width, out);
    }
    r += take;
  }
}

bool PageRows::kept(uint32_t index) const {
  return piece_index_[0] == int64_t(index) || piece_index_[1] == int64_t(index);
}

// Strip `index`, or row of tiles `index`, as stored samples: one of the two kept, else decoded
// over the one used less recently. Two, because the converter's bands overlap by a row on each
// side: a band that starts in the row of tiles before the one it is in needs both.
const uint8_t* PageRows::decode_piece_row(TIFF* tif, uint32_t index) {
  for (int k = 0; k < 2; ++k)
    if (piece_index_[k] == int64_t(index)) {
      last_used_ = k;
      return pieces_[k].data();
    }
  const int slot = 1 - last_used_;
  std::vector<uint8_t>& piece = pieces_[slot];
  piece_index_[slot] = -1;  // until it is whole
  const uint64_t y0 = uint64_t(index) * piece_rows_, rows = std::min<uint64_t>(piece_rows_, f_.height - y0);
  piece.resize(size_t(rows) * row_);
  for (uint32_t part = 0, n = parts(); part < n; ++part) decode_part(tif, index, part, piece.data());
  piece_index_[slot] = index;
  last_used_ = slot;
  return piece.data();
}

void PageRows::decode_part(TIFF* tif, uint32_t index, uint32_t part, uint8_t* piece) {
  const uint64_t y0 = uint64_t(index) * piece_rows_, rows = std::min<uint64_t>(piece_rows_, f_.height - y0);
  if (!f_.tile_width) {
    const tmsize_t bytes = tmsize_t(rows * row_);
    if (TIFFReadEncodedStrip(tif, index, piece, bytes) != bytes)
      throw Error(with_message(what_ + ": TIFF data is truncated or corrupt in strip " + std::to_string(index) +
                               " (rows from " + std::to_string(y0) + ")"));
    verify_piece(tif, index);
    return;
  }
  const size_t voxel = f_.sample_bytes(), tile_row = size_t(f_.tile_width) * voxel;
  const uint64_t x = uint64_t(part) * f_.tile_width;
  decode_tile(tif, uint32_t(x), uint32_t(y0));
  const size_t width = size_t(std::min<uint64_t>(f_.tile_width, f_.width - x)) * voxel;
  for (uint64_t k = 0; k < rows; ++k)  // the tiles at the right and bottom edges are clipped
    std::memcpy(piece + row_ * k + size_t(x) * voxel, tile_.data() + tile_row * k, width);
}

// The tile at (x, y) into tile_, whole (its padding included).
void PageRows::decode_tile(TIFF* tif, uint32_t x, uint32_t y) {
  const tmsize_t bytes = tmsize_t(size_t(f_.tile_width) * f_.tile_height * f_.sample_bytes());
  tile_.resize(size_t(bytes));
  const uint32_t index = TIFFComputeTile(tif, x, y, 0, 0);
  if (TIFFReadEncodedTile(tif, index, tile_.data(), bytes) != bytes)
    throw Error(with_message(what_ + ": TIFF data is truncated or corrupt in tile " + std::to_string(index) + " (at x " +
                             std::to_string(x) + ", y " + std::to_string(y) + ")"));
  verify_piece(tif, index);
}

}  // namespace sparsecast::tiff
