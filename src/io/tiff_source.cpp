// TIFF stacks with libtiff: one multi-page file (one page per z slice; classic or BigTIFF) or a
// directory of single-page files sorted by name. Scalar 8/16/32-bit integers and 32/64-bit floats
// (kept as sample_format.hpp says), in strips or tiles. An OME-TIFF gives the spacing and, with several
// channels, the pages of one channel. Each slice is read when asked for, so memory stays bounded.
#include <tiffio.h>

#include <algorithm>
#include <cstdio>
#include <cstdarg>
#include <cstring>
#include <filesystem>
#include <memory>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/ome_xml.hpp"
#include "io/sample_format.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

// The converter holds a slab of whole pages in memory, so one page may not be larger than this,
// whatever its strips claim: a page is one z slice, and 4 GiB is a 65536 x 32768 uint16 slice.
constexpr uint64_t kMaxPageBytes = uint64_t(4) << 30;
// A tile is decoded into a buffer of its own, so a tile may be as large as the page or this,
// whatever its tags claim: writers use up to 1024x1024 tiles, also on small pages.
constexpr uint64_t kMaxTileBytes = uint64_t(16) << 20;

// libtiff prints warnings (unknown ImageJ tags and the like) to stderr by default; keep quiet.
void quiet_handler(const char*, const char*, va_list) {}

// Closes the TIFF on every path out, exceptions included (the fuzzer found the leak without it).
struct TiffCloser {
  void operator()(TIFF* t) const { TIFFClose(t); }
};
using TiffHandle = std::unique_ptr<TIFF, TiffCloser>;

struct PageFormat {
  uint32_t width = 0, height = 0;
  SampleType sample = SampleType::U8;  // as stored (libtiff gives native byte order)
  VoxelType type = VoxelType::UInt8;   // as kept: voxel_type_for(sample)
  size_t sample_bytes() const { return sample_size(sample); }
  uint32_t tile_width = 0, tile_height = 0;  // 0 for a striped page
};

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
  }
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

// Refuses a page whose decoded bytes could not come from its strips (or tiles), before any memory is sized
// by it: a 4294967295-pixel-wide page in a 300-byte file used to take 4 GiB per slice of a slab.
// Every strip must lie inside the file; uncompressed strips must hold rows * scanline bytes, and
// compressed ones must be able to decode to them (see max_decoded).
void check_page_bytes(TIFF* tif, const PageFormat& f, const std::string& what) {
  // The page as kept (a float64 page is kept as float32, an int8 one as int16): the larger of
  // the stored and the kept bytes is what the reader holds.
  const uint64_t row = checked::mul(f.width, std::max(f.sample_bytes(), voxel_size(f.type)), what + ": TIFF row");
  const uint64_t page = checked::mul(row, f.height, what + ": TIFF page");
  const uint64_t stored_page = checked::mul(checked::mul(f.width, f.sample_bytes(), what), f.height, what);
  if (page > kMaxPageBytes)
    throw Error(what + " is " + std::to_string(f.width) + "x" + std::to_string(f.height) + " " +
                std::string(voxel_type_name(f.type)) + ", " + std::to_string(page) +
                " bytes: pages over 4 GiB are refused, since the converter holds whole pages in memory");
  uint16_t compression = COMPRESSION_NONE;
  TIFFGetFieldDefaulted(tif, TIFFTAG_COMPRESSION, &compression);
  const uint64_t file_size = TIFFGetSizeProc(tif)(TIFFClientdata(tif));
  const bool tiled = f.tile_width != 0;
  if (tiled) check_tile_size(f, page, what);
  const char* piece = tiled ? "tile " : "strip ";
  uint64_t stored = 0;
  const uint32_t pieces = tiled ? TIFFNumberOfTiles(tif) : TIFFNumberOfStrips(tif);
  if (pieces == 0) throw Error(what + " has no " + (tiled ? "tiles" : "strips"));
  for (uint32_t s = 0; s < pieces; ++s) {
    const uint64_t offset = TIFFGetStrileOffset(tif, s), bytes = TIFFGetStrileByteCount(tif, s);
    if (!checked::within(offset, bytes, file_size))
      throw Error(what + " is truncated: " + piece + std::to_string(s) + " (" + std::to_string(bytes) +
                  " bytes at offset " + std::to_string(offset) + ") passes the end of the file (" +
                  std::to_string(file_size) + " bytes)");
    stored += bytes;  // cannot wrap: each strip or tile lies inside the file
  }
  const uint64_t most = max_decoded(compression, stored);
  if (most < stored_page)
    throw Error(what + " is truncated: its " + (tiled ? "tiles" : "strips") + " hold " + std::to_string(stored) +
                " bytes" +
                (compression == COMPRESSION_NONE ? std::string()
                                                 : " of compression " + std::to_string(compression) +
                                                       ", which decode to at most " + std::to_string(most)) +
                ", too few for " + std::to_string(f.width) + "x" + std::to_string(f.height) + " " +
                std::string(sample_type_name(f.sample)) + " (" + std::to_string(stored_page) + " bytes)");
}

// Strips of any RowsPerStrip, each decoded straight into its rows of the page.
void read_strips(TIFF* tif, const PageFormat& f, uint8_t* dst, const std::string& what) {
  const size_t row = size_t(f.width) * f.sample_bytes();
  uint32_t per_strip = f.height;
  TIFFGetFieldDefaulted(tif, TIFFTAG_ROWSPERSTRIP, &per_strip);
  per_strip = std::clamp(per_strip, 1u, f.height);
  if (TIFFNumberOfStrips(tif) != checked::ceil_div(f.height, per_strip))
    throw Error(what + ": " + std::to_string(TIFFNumberOfStrips(tif)) + " strips for " + std::to_string(f.height) +
                " rows of " + std::to_string(per_strip));
  // 64-bit row counter: y + per_strip can pass 2^32 for a tall page.
  for (uint64_t s = 0, y = 0; y < f.height; ++s, y += per_strip) {
    const size_t bytes = row * std::min<uint64_t>(per_strip, f.height - y);
    if (TIFFReadEncodedStrip(tif, uint32_t(s), dst + row * y, tmsize_t(bytes)) != tmsize_t(bytes))
      throw Error(what + ": TIFF data is truncated or corrupt in strip " + std::to_string(s) + " (rows from " +
                  std::to_string(y) + ")");
  }
}

// Tiles into their places in the page; the tiles at the right and bottom edges are clipped.
void read_tiles(TIFF* tif, const PageFormat& f, uint8_t* dst, const std::string& what) {
  const size_t voxel = f.sample_bytes(), row = size_t(f.width) * voxel;
  const size_t tile_row = size_t(f.tile_width) * voxel, tile_bytes = tile_row * f.tile_height;
  if (size_t(TIFFTileSize(tif)) != tile_bytes) throw Error(what + ": unexpected TIFF tile size");
  std::vector<uint8_t> tile(tile_bytes);
  // 64-bit counters: x + tile width can pass 2^32 (a page 2^32 - 1 wide with 2^31-wide tiles).
  for (uint64_t y = 0; y < f.height; y += f.tile_height)
    for (uint64_t x = 0; x < f.width; x += f.tile_width) {
      const uint32_t index = TIFFComputeTile(tif, uint32_t(x), uint32_t(y), 0, 0);
      if (TIFFReadEncodedTile(tif, index, tile.data(), tmsize_t(tile_bytes)) != tmsize_t(tile_bytes))
        throw Error(what + ": TIFF data is truncated or corrupt in tile " + std::to_string(index) + " (at x " +
                    std::to_string(x) + ", y " + std::to_string(y) + ")");
      const size_t width = size_t(std::min<uint64_t>(f.tile_width, f.width - x)) * voxel;
      const uint64_t rows = std::min<uint64_t>(f.tile_height, f.height - y);
      for (uint64_t r = 0; r < rows; ++r)
        std::memcpy(dst + row * (y + r) + size_t(x) * voxel, tile.data() + tile_row * r, width);
    }
}

// Decodes a page as stored, then keeps it as f.type (sample_format's widening rules): in place
// where the stored and kept sizes agree (uint32/int32 -> float32, native types untouched),
// through `scratch` where they differ (int8 -> int16, float64 -> float32).
void read_page(TIFF* tif, const PageFormat& f, uint8_t* dst, std::vector<uint8_t>& scratch, const std::string& what) {
  if (size_t(TIFFScanlineSize(tif)) != size_t(f.width) * f.sample_bytes())
    throw Error(what + ": unexpected TIFF scanline size");
  const size_t count = size_t(f.width) * f.height;
  const bool in_place = f.sample_bytes() == voxel_size(f.type);
  uint8_t* stored = dst;
  if (!in_place) {
    scratch.resize(count * f.sample_bytes());
    stored = scratch.data();
  }
  if (f.tile_width != 0) read_tiles(tif, f, stored, what);
  else read_strips(tif, f, stored, what);
  convert_samples({f.sample, false}, stored, count, dst);
}

// The OME-XML of the current page's ImageDescription, if it holds any.
std::optional<OmePixels> read_ome(TIFF* tif, const std::string& what) {
  const char* description = nullptr;
  if (!TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &description) || !description) return std::nullopt;
  return parse_ome_xml(description, what);
}

class TiffSource : public SlabSource {
 public:
  TiffSource(const std::string& path, const RawReadOptions& options) : path_(path) {
    TIFFSetWarningHandler(quiet_handler);
    TIFFSetErrorHandler(quiet_handler);
    if (std::filesystem::is_directory(path)) {
      refuse_plane_options(options, path, "is a directory of slices");
      for (const auto& e : std::filesystem::directory_iterator(path)) {
        const std::string ext = e.path().extension().string();
        if (e.is_regular_file() && (ext == ".tif" || ext == ".tiff" || ext == ".TIF" || ext == ".TIFF"))
          files_.push_back(e.path().string());
      }
      std::sort(files_.begin(), files_.end());
      if (files_.empty()) throw Error("directory '" + path + "' holds no .tif/.tiff slices");
      const TiffHandle first(open(files_[0]));
      const std::string what = "'" + files_[0] + "'";
      format_ = read_format(first.get(), what);
      check_single_page(first.get(), what);
      check_page_bytes(first.get(), format_, what);
      info_.dims = {format_.width, format_.height, checked::to_u32(files_.size(), "'" + path + "': slice count")};
    } else {
      tif_.reset(open(path));
      format_ = read_format(tif_.get(), "'" + path + "'");
      check_page_bytes(tif_.get(), format_, "'" + path + "' page 0");
      const tdir_t pages = TIFFNumberOfDirectories(tif_.get());
      if (pages == 0) throw Error("'" + path + "' has no TIFF pages");
      info_.dims = {format_.width, format_.height, pages};
      // OME-XML that does not parse or does not describe this file's pages (a file of a
      // multi-file set, several Images) is an error only where planes are asked for; otherwise
      // the pages are read as z slices, as before OME-XML was read at all, with a warning.
      std::string problem;
      try {
        ome_ = read_ome(tif_.get(), "'" + path + "'");
        if (ome_) problem = ome_layout_problem(pages);
      } catch (const Error& e) {
        problem = e.what();
      }
      if (!problem.empty()) {
        if (options.channel || options.timepoint) throw Error(problem);
        std::fprintf(stderr, "sparsecast: warning: %s; its %u pages are read as z slices\n", problem.c_str(),
                     unsigned(pages));
        ome_.reset();
      }
      if (ome_) use_ome(options);
      else refuse_plane_options(options, path, "is not an OME-TIFF");
    }
    info_.type = format_.type;
    checked::volume_bytes(info_.dims, info_.type, "'" + path + "': TIFF volume " + format_dims(info_.dims));
  }
  const VolumeInfo& info() const override { return info_; }
  std::string description() const override {
    if (!files_.empty()) return "tiff stack " + path_ + " (" + std::to_string(files_.size()) + " files)";
    if (!ome_) return "tiff " + path_;
    std::string d = "ome-tiff " + path_ + " (spacing in " + ome_->unit;
    if (ome_->size_c > 1) d += "; channel " + std::to_string(channel_) + " of " + std::to_string(ome_->size_c);
    if (ome_->size_time > 1)
      d += "; timepoint " + std::to_string(timepoint_) + " of " + std::to_string(ome_->size_time) +
           ", the others are not read";
    return d + ")";
  }
  nlohmann::json metadata() const override {
    nlohmann::json m = nlohmann::json::object();
    if (sample_type_of(format_.type) != format_.sample) {  // widened or rounded
      m["stored_type"] = sample_type_name(format_.sample);
      m["notes"] = {std::string(sample_type_name(format_.sample)) + " samples stored as " +
                    std::string(voxel_type_name(format_.type)) +
                    (converts_exactly(format_.sample) ? " (exact)" : " (rounded to nearest; exact up to 2^24)")};
    }
    return m;
  }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    const size_t slice = size_t(format_.width) * format_.height * voxel_size(format_.type);
    for (uint32_t i = 0; i < count; ++i) {
      const uint32_t k = z + i;
      if (files_.empty()) {
        const uint32_t page = ome_ ? uint32_t(ome_->page(k, channel_, timepoint_)) : k;
        const std::string what = "'" + path_ + "' page " + std::to_string(page);
        go_to_page(page, what);
        const PageFormat f = read_format(tif_.get(), what);
        check_same(f, what);
        check_page_bytes(tif_.get(), f, what);
        read_page(tif_.get(), f, dst + slice * i, scratch_, what);
      } else {
        const std::string what = "'" + files_[k] + "'";
        const TiffHandle tif(open(files_[k]));
        const PageFormat f = read_format(tif.get(), what);
        check_same(f, what);
        check_single_page(tif.get(), what);
        check_page_bytes(tif.get(), f, what);
        read_page(tif.get(), f, dst + slice * i, scratch_, what);
      }
    }
  }

 private:
  static TIFF* open(const std::string& file) {
    // "m": no memory mapping. libtiff maps the whole file by default, and every page of the map
    // that decoding touches counts as resident: a 4.6 GB BigTIFF converted with 4.8 GB peak RSS
    // (reads through a file descriptor: 0.3 GB, at the same speed).
    TIFF* tif = TIFFOpen(file.c_str(), "rm");
    if (!tif) throw Error("'" + file + "' is not a readable TIFF");
    return tif;
  }
  // An OME-TIFF: z is SizeZ, the pages of one channel at one timepoint (0 unless asked), the
  // physical sizes the spacing.
  // Only OME-TIFFs whose planes are all in this file, one per page in DimensionOrder, are read.
  // Why the OME-XML does not describe this file's pages ("" if it does).
  std::string ome_layout_problem(uint32_t pages) const {
    const OmePixels& p = *ome_;
    const std::string what = "'" + path_ + "'";
    if (p.planes() != pages)
      return what + ": its OME-XML has SizeZ*SizeC*SizeT = " + std::to_string(p.size_z) + "*" +
             std::to_string(p.size_c) + "*" + std::to_string(p.size_time) + " = " + std::to_string(p.planes()) +
             " planes but the file has " + std::to_string(pages) +
             " pages (OME-TIFFs split over several files are not supported)";
    if (p.size_x != format_.width || p.size_y != format_.height)
      return what + ": its OME-XML SizeX x SizeY " + std::to_string(p.size_x) + "x" + std::to_string(p.size_y) +
             " differs from page 0 (" + std::to_string(format_.width) + "x" + std::to_string(format_.height) + ")";
    return "";
  }
  void use_ome(const RawReadOptions& options) {
    const std::optional<uint32_t> channel = options.channel;
    const OmePixels& p = *ome_;
    const std::string what = "'" + path_ + "'";
    if (p.size_c > 1 && !channel)
      throw Error(what + " is an OME-TIFF with " + std::to_string(p.size_c) + " channels: pass --channel 0.." +
                  std::to_string(p.size_c - 1) + " to convert one of them");
    if (channel && *channel >= p.size_c)
      throw Error(what + ": --channel " + std::to_string(*channel) + " does not exist (the OME-TIFF has " +
                  std::to_string(p.size_c) + " channel" + (p.size_c == 1 ? "" : "s") + ", 0.." +
                  std::to_string(p.size_c - 1) + ")");
    if (options.timepoint && *options.timepoint >= p.size_time)
      throw Error(what + ": --timepoint " + std::to_string(*options.timepoint) + " does not exist (the OME-TIFF has " +
                  std::to_string(p.size_time) + " timepoint" + (p.size_time == 1 ? "" : "s") + ", 0.." +
                  std::to_string(p.size_time - 1) + ")");
    channel_ = channel.value_or(0);
    timepoint_ = options.timepoint.value_or(0);
    info_.dims[2] = p.size_z;
    info_.spacing = p.spacing;
  }
  // A slice of a directory stack is one page; reading page 0 of a multi-page file and dropping
  // the rest silently lost most of the data.
  static void check_single_page(TIFF* tif, const std::string& what) {
    if (!TIFFLastDirectory(tif))
      throw Error(what + " has more than one page; a directory of TIFF slices takes single-page files "
                         "(open a multi-page file by its own name)");
  }
  // Makes page k current: a later page with TIFFReadDirectory (slabs are read in order; the pages
  // of one OME channel skip the others), an earlier one with TIFFSetDirectory, which walks from the
  // first page. tdir_t is 32-bit; the cast to uint16_t this replaces read page 0 for page 65536.
  void go_to_page(uint32_t k, const std::string& what) {
    if (k == page_) return;
    bool ok = true;
    if (page_ != kNoPage && k > page_) {
      for (uint32_t p = page_; ok && p < k; ++p) ok = TIFFReadDirectory(tif_.get());
    } else {
      ok = TIFFSetDirectory(tif_.get(), tdir_t(k));
    }
    page_ = ok ? k : kNoPage;
    if (!ok) throw Error(what + " cannot be read");
  }
  void check_same(const PageFormat& f, const std::string& what) const {
    if (f.width != format_.width || f.height != format_.height || f.sample != format_.sample)
      throw Error(what + " differs in size or type from the first slice");
  }
  std::string path_;
  std::vector<std::string> files_;
  TiffHandle tif_;
  static constexpr uint32_t kNoPage = UINT32_MAX;
  uint32_t page_ = 0;  // the current page of tif_ (TIFFOpen reads the first), kNoPage after an error
  PageFormat format_;
  VolumeInfo info_;
  std::optional<OmePixels> ome_;
  uint32_t channel_ = 0, timepoint_ = 0;
  std::vector<uint8_t> scratch_;  // a stored page whose samples are narrower or wider than kept
};

}  // namespace

std::unique_ptr<SlabSource> open_tiff_source(const std::string& path, const RawReadOptions& options) {
  return std::make_unique<TiffSource>(path, options);
}

}  // namespace sparsecast
