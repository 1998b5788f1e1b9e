// TIFF stacks with libtiff: one multi-page file (one page per z slice; classic or BigTIFF) or a
// directory of single-page files sorted by name. Scalar 8/16/32-bit integers and 32/64-bit floats
// (kept as sample_format.hpp says), in strips or tiles. An OME-TIFF gives the spacing and, with several
// channels, the pages of one channel. Every page is checked before the run (its IFD and its strips
// inside the file, the IFD chain without loops); each slice is then read when asked for, in
// strips or rows of tiles (tiff_page.cpp), so memory stays bounded by the slab, or, for pages
// over kRowPageBytes, by the bands of rows the converter asks for and the pieces under a wave
// of them (prepare_rows).
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <unordered_map>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/ome_xml.hpp"
#include "io/sample_format.hpp"
#include "io/slab_source.hpp"
#include "io/tiff_page.hpp"

namespace sparsecast {
namespace {

using tiff::PageFormat;

// Pages above this (as kept) are read by rows: a slab of brick-depth such pages would be
// gigabytes, and a 1.2 GB page of zeros took 1.7 GB of RSS when its slice was held whole.
constexpr uint64_t kRowPageBytes = uint64_t(64) << 20;

// An unsigned integer of `bytes` at `offset` in the file, in its byte order; nullopt past the end.
std::optional<uint64_t> read_uint(TIFF* tif, uint64_t offset, size_t bytes) {
  uint8_t b[8] = {};
  if (offset > uint64_t(INT64_MAX) || ::pread(TIFFFileno(tif), b, bytes, off_t(offset)) != ssize_t(bytes))
    return std::nullopt;
  uint64_t v = 0;
  for (size_t i = 0; i < bytes; ++i) v |= uint64_t(b[TIFFIsBigEndian(tif) ? bytes - 1 - i : i]) << (8 * i);
  return v;
}

// Whether the IFD at `offset` (its entry count, entries and next offset) lies inside the file.
bool ifd_inside(TIFF* tif, uint64_t offset, uint64_t file_size) {
  const bool big = TIFFIsBigTIFF(tif);
  const std::optional<uint64_t> count = read_uint(tif, offset, big ? 8 : 2);
  // count < file_size, so 20 * count + 16 cannot wrap.
  return count && *count < file_size && checked::within(offset, big ? 16 + 20 * *count : 6 + 12 * *count, file_size);
}

// The offset of the IFD after the current one (0 at the last; nullopt if unreadable), read from
// the file: libtiff does not say it, and a loop or an IFD past the end must be told from a
// corrupt IFD. libtiff read the current IFD, so its entry count and next offset are in the file.
std::optional<uint64_t> next_ifd_offset(TIFF* tif) {
  const bool big = TIFFIsBigTIFF(tif);
  const uint64_t at = TIFFCurrentDirOffset(tif);
  const std::optional<uint64_t> count = read_uint(tif, at, big ? 8 : 2);
  if (!count || *count > (uint64_t(1) << 40)) return std::nullopt;
  return read_uint(tif, at + (big ? 8 + 20 * *count : 2 + 12 * *count), big ? 8 : 4);
}

// The pieces prepare_rows decodes for the next wave of the converter's band tasks, at most this
// many bytes of them and this many: two 512-row rows of tiles of a 34640-wide uint8 page are 35
// MB. A wave that needs more (many slices of large pages, short strips) is read as before, each
// thread decoding into a cache of its own.
constexpr uint64_t kPreparedBytes = uint64_t(64) << 20;
constexpr size_t kPreparedPieces = 64;

// One open TIFF and the page (or file of a stack) it is at, with its row decoder: the source
// has one for read_slices and one per thread for read_rows (libtiff handles are not shared).
struct Reader {
  tiff::Handle tif;
  int64_t slice = -1;  // the slice whose page is current, -1 for none
  tiff::PageRows rows;
};

class TiffSource : public SlabSource {
 public:
  TiffSource(const std::string& path, const RawReadOptions& options) : path_(path) {
    std::error_code ec;
    const bool directory = std::filesystem::is_directory(path, ec);
    if (ec && ec != std::errc::no_such_file_or_directory) throw Error("cannot open '" + path + "': " + ec.message());
    if (directory) {
      refuse_plane_options(options, path, "is a directory of slices");
      list_slices();
      format_ = tiff::read_format(tiff::open(files_[0]).get(), quoted(files_[0]));
      // Every slice before the run: a bad one is found before an output is written.
      for (const std::string& file : files_) check_slice_file(tiff::open(file).get(), quoted(file));
      info_.dims = {format_.width, format_.height, checked::to_u32(files_.size(), quoted(path) + ": slice count")};
    } else {
      main_.tif = tiff::open(path);
      TIFF* tif = main_.tif.get();
      format_ = tiff::read_format(tif, quoted(path));
      // OME-XML that does not parse or does not describe this file's pages (a file of a
      // multi-file set, several Images) is an error only where planes are asked for; otherwise
      // the pages are read as z slices, as before OME-XML was read at all, with a warning.
      std::string problem;
      try {
        ome_ = read_ome(tif, quoted(path));
      } catch (const Error& e) {
        problem = e.what();
      }
      const uint32_t pages = scan_pages(tif, options.allow_truncated);
      info_.dims = {format_.width, format_.height, pages};
      if (ome_) problem = ome_layout_problem(pages);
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
    checked::volume_bytes(info_.dims, info_.type, quoted(path) + ": TIFF volume " + format_dims(info_.dims));
  }
  const VolumeInfo& info() const override { return info_; }
  uint32_t channel_count() const override { return ome_ && !picked_ ? ome_->size_c : 1; }
  std::vector<ChannelDisplay> channel_display() const override {
    std::vector<ChannelDisplay> out(channel_count());
    if (!ome_) return out;
    const uint32_t first = picked_ ? channel_ : 0;
    for (uint32_t c = first; c < ome_->channels.size() && c - first < out.size(); ++c) out[c - first] = ome_->channels[c];
    return out;
  }
  std::string description() const override {
    if (!files_.empty()) return "tiff stack " + path_ + " (" + std::to_string(files_.size()) + " files)";
    if (!ome_) return "tiff " + path_;
    std::string d = "ome-tiff " + path_ + " (spacing in " + ome_->unit;
    if (ome_->size_c > 1)
      d += picked_ ? "; channel " + std::to_string(channel_) + " of " + std::to_string(ome_->size_c)
                   : "; " + std::to_string(ome_->size_c) + " channels";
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
    if (truncated_) m["notes"].push_back(*truncated_);
    // The spacing's unit, as OME-Zarr's axes give theirs (scene/overlays' spacing_unit_of reads
    // both: the scale bar's unit). Mixed units were converted to µm when the XML was read.
    if (ome_) m["units"] = {{"x", ome_->unit}, {"y", ome_->unit}, {"z", ome_->unit}};
    return m;
  }
  // Large pages by rows, each thread through a TIFF handle of its own.
  bool reads_rows() const override { return format_.kept_page_bytes() > kRowPageBytes; }
  void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
    const size_t bytes = size_t(rows) * format_.width * voxel_size(format_.type);
    for (uint32_t i = 0; i < count; ++i) {
      if (copy_prepared(z + i, y, rows, dst + bytes * i)) continue;
      Reader& reader = readers_.local();
      go_to(reader, z + i);
      reader.rows.read(reader.tif.get(), y, rows, dst + bytes * i);
    }
  }
  void prepare_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows) override;
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    const size_t slice = format_.kept_page_bytes();
    for (uint32_t i = 0; i < count; ++i) {
      go_to(main_, z + i);
      main_.rows.read(main_.tif.get(), 0, format_.height, dst + slice * i);
    }
  }

 private:
  static std::string quoted(const std::string& s) { return "'" + s + "'"; }
  std::string page_what(uint32_t page) const { return quoted(path_) + " page " + std::to_string(page); }

  // The .tif/.tiff files of the directory, sorted by name; a slice whose type cannot be told (a
  // symlink loop, no permission) is an error naming it.
  void list_slices() {
    std::error_code ec;
    std::filesystem::directory_iterator it(path_, ec), end;
    for (; !ec && it != end; it.increment(ec)) {
      const std::string ext = it->path().extension().string();
      if (ext != ".tif" && ext != ".tiff" && ext != ".TIF" && ext != ".TIFF") continue;
      std::error_code type_ec;
      const bool regular = it->is_regular_file(type_ec);
      if (type_ec) throw Error("cannot open '" + it->path().string() + "': " + type_ec.message());
      if (regular) files_.push_back(it->path().string());
    }
    if (ec) throw Error("cannot list '" + path_ + "': " + ec.message());
    std::sort(files_.begin(), files_.end());
    if (files_.empty()) throw Error("directory '" + path_ + "' holds no .tif/.tiff slices");
  }
  void check_slice_file(TIFF* tif, const std::string& what) const {
    const PageFormat f = tiff::read_format(tif, what);
    check_same(f, what);
    check_single_page(tif, what);
    tiff::check_page_bytes(tif, f, what);
  }

  // Walks the IFD chain once before the run: each page's format and strips are checked and its
  // IFD offset kept (go_to then reaches any page at once). A page that cannot be read (its IFD or
  // a strip past the end of the file, an IFD libtiff refuses) is an error naming it, or with
  // `allow_truncated` the end of the volume, with a warning; an IFD chain that loops is an
  // error either way. Returns the page count.
  uint32_t scan_pages(TIFF* tif, bool allow_truncated) {
    const uint64_t file_size = TIFFGetSizeProc(tif)(TIFFClientdata(tif));
    std::unordered_map<uint64_t, uint32_t> seen;
    for (uint32_t k = 0;; ++k) {
      const std::string what = page_what(k);
      try {
        const PageFormat f = tiff::read_format(tif, what);
        check_same(f, what);
        tiff::check_page_bytes(tif, f, what);
      } catch (const tiff::Truncated& e) {
        if (k == 0 || !allow_truncated)
          throw Error(std::string(e.what()) + (k == 0 ? "" : "; convert --allow-truncated reads the pages before it"));
        return stop_at(k, e.what());
      }
      const uint64_t here = TIFFCurrentDirOffset(tif);
      seen.emplace(here, k);
      offsets_.push_back(here);
      if (TIFFLastDirectory(tif)) return k + 1;
      const std::optional<uint64_t> next = next_ifd_offset(tif);
      if (next)
        if (auto loop = seen.find(*next); loop != seen.end())
          throw Error(page_what(k + 1) + ": the IFD chain loops (page " + std::to_string(k) +
                      " points back to the IFD of page " + std::to_string(loop->second) + ")");
      // Page k + 1's IFD: past the end of the file, a truncation; one libtiff refuses, in its
      // words. Either ends the volume with --allow-truncated (the pages before it are read).
      std::string problem;
      if (!next || !ifd_inside(tif, *next, file_size)) {
        problem = page_what(k + 1) + " is truncated: its IFD (at offset " + (next ? std::to_string(*next) : "?") +
                  ") passes the end of the file (" + std::to_string(file_size) + " bytes)";
      } else {
        tiff::last_message();
        if (TIFFReadDirectory(tif)) continue;
        const std::string m = tiff::last_message();
        problem = page_what(k + 1) + " cannot be read" + (m.empty() ? "" : " (libtiff: " + m + ")");
      }
      if (!allow_truncated) throw Error(problem + "; convert --allow-truncated reads the pages before it");
      return stop_at(k + 1, problem);
    }
  }
  uint32_t stop_at(uint32_t pages, const std::string& problem) {
    truncated_ = problem + "; --allow-truncated: " + std::to_string(pages) + " slice" + (pages == 1 ? "" : "s") +
                 " read, the rest of the file is lost";
    std::fprintf(stderr, "sparsecast: warning: %s\n", truncated_->c_str());
    return pages;
  }

  // Makes slice k's page current in `r`: another file of a stack is opened, a page of the file
  // is reached by its IFD offset (kept by scan_pages). tdir_t is 32-bit; the cast to uint16_t an
  // earlier version made read page 0 for page 65536.
  void go_to(Reader& r, uint32_t k) {
    if (r.slice == int64_t(k)) return;
    r.slice = -1;  // until the page is current
    std::string what;
    if (!files_.empty()) {
      what = quoted(files_.at(k));
      r.tif = tiff::open(files_[k]);
    } else {
      const uint32_t page = ome_ ? uint32_t(ome_->page(k, channel_, timepoint_)) : k;
      what = page_what(page);
      if (!r.tif) r.tif = tiff::open(path_);
      tiff::last_message();
      if (!TIFFSetSubDirectory(r.tif.get(), offsets_.at(page))) {
        const std::string m = tiff::last_message();
        throw Error(what + " cannot be read" + (m.empty() ? "" : " (libtiff: " + m + ")"));
      }
    }
    const PageFormat f = tiff::read_format(r.tif.get(), what);
    check_same(f, what);  // the file may have changed since the scan
    r.rows.reset(f, what);
    r.slice = k;
  }

  // The OME-XML of the current page's ImageDescription, if it holds any.
  static std::optional<OmePixels> read_ome(TIFF* tif, const std::string& what) {
    const char* description = nullptr;
    if (!TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &description) || !description) return std::nullopt;
    return parse_ome_xml(description, what);
  }
  // An OME-TIFF: z is SizeZ, the pages of one channel at one timepoint (0 unless asked), the
  // physical sizes the spacing.
  // Only OME-TIFFs whose planes are all in this file, one per page in DimensionOrder, are read.
  // Why the OME-XML does not describe this file's pages ("" if it does).
  std::string ome_layout_problem(uint32_t pages) const {
    const OmePixels& p = *ome_;
    const std::string what = quoted(path_);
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
    const std::string what = quoted(path_);
    // Without --channel the source stands for every channel (channel 0 is read; the converter
    // opens each in turn); with it, for the one it reads.
    if (!channel && p.size_c > kMaxChannels)
      throw Error(what + " is an OME-TIFF with " + std::to_string(p.size_c) + " channels; a brick file holds at most " +
                  std::to_string(kMaxChannels) + " (--channel N converts one)");
    if (channel && *channel >= p.size_c)
      throw Error(what + ": --channel " + std::to_string(*channel) + " does not exist (the OME-TIFF has " +
                  std::to_string(p.size_c) + " channel" + (p.size_c == 1 ? "" : "s") + ", 0.." +
                  std::to_string(p.size_c - 1) + ")");
    if (options.timepoint && *options.timepoint >= p.size_time)
      throw Error(what + ": --timepoint " + std::to_string(*options.timepoint) + " does not exist (the OME-TIFF has " +
                  std::to_string(p.size_time) + " timepoint" + (p.size_time == 1 ? "" : "s") + ", 0.." +
                  std::to_string(p.size_time - 1) + ")");
    channel_ = channel.value_or(0);
    picked_ = channel.has_value();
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
  void check_same(const PageFormat& f, const std::string& what) const {
    if (f.width != format_.width || f.height != format_.height || f.sample != format_.sample)
      throw Error(what + " differs in size or type from the first slice");
  }
  // A piece prepare_rows decoded: rows [y0, y0 + rows) of a slice, as stored.
  struct Prepared {
    int64_t slice = -1;  // -1: free; its buffer is kept for the next piece (fresh pages are dear)
    uint32_t y0 = 0, rows = 0;
    bool ready = false;  // decoded
    std::vector<uint8_t> stored;
  };
  bool copy_prepared(uint32_t z, uint32_t y, uint32_t rows, uint8_t* dst) const;

  std::string path_;
  std::vector<std::string> files_;
  std::vector<uint64_t> offsets_;  // each page's IFD offset (multi-page files)
  Reader main_;  // read_slices; with prepare_rows, the page whose pieces are planned
  tbb::enumerable_thread_specific<Reader> readers_;
  std::vector<Prepared> prepared_;
  PageFormat format_;
  VolumeInfo info_;
  std::optional<OmePixels> ome_;
  std::optional<std::string> truncated_;  // what --allow-truncated dropped, for `info`
  uint32_t channel_ = 0, timepoint_ = 0;
  bool picked_ = false;  // --channel given: this source is that one channel
};

// The pieces under the rows, slice by slice, those already decoded kept. Each part (a tile of a
// row of tiles; a strip is one part) is a task: the threads decode a row of tiles together, each
// through its own handle, instead of each decoding it whole.
void TiffSource::prepare_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows) {
  struct Want {
    uint32_t slice, index, y0, rows, parts;
    size_t row;
  };
  std::vector<Want> wanted;
  uint64_t bytes = 0;
  for (uint32_t k = z; k < z + count && rows; ++k) {
    go_to(main_, k);  // the pages may differ in their strips or tiles
    const uint64_t h = main_.rows.piece_rows();
    for (uint64_t t = y / h; t * h < uint64_t(y) + rows; ++t) {
      const uint32_t n = uint32_t(std::min<uint64_t>(h, format_.height - t * h));
      wanted.push_back({k, uint32_t(t), uint32_t(t * h), n, main_.rows.parts(), main_.rows.stored_row()});
      bytes += uint64_t(n) * main_.rows.stored_row();
    }
    if (bytes > kPreparedBytes || wanted.size() > kPreparedPieces) break;  // will not fit
  }
  const bool fits = bytes <= kPreparedBytes && wanted.size() <= kPreparedPieces;
  auto is = [](const Prepared& p, const Want& w) { return p.slice == int64_t(w.slice) && p.y0 == w.y0; };
  for (Prepared& p : prepared_)
    if (!fits || !p.ready || std::none_of(wanted.begin(), wanted.end(), [&](const Want& w) { return is(p, w); }))
      p.slice = -1, p.ready = false;
  if (!fits) return;
  struct Part {
    size_t piece;
    uint32_t slice, index, part;
  };
  std::vector<Part> parts;
  for (const Want& w : wanted) {
    if (std::any_of(prepared_.begin(), prepared_.end(), [&](const Prepared& p) { return is(p, w); })) continue;
    size_t i = 0;
    while (i < prepared_.size() && prepared_[i].slice >= 0) ++i;
    if (i == prepared_.size()) prepared_.emplace_back();
    Prepared& p = prepared_[i];
    p.slice = w.slice, p.y0 = w.y0, p.rows = w.rows;
    p.stored.resize(size_t(w.rows) * w.row);  // reused, mostly at its size: neither filled nor fresh
    for (uint32_t part = 0; part < w.parts; ++part) parts.push_back({i, w.slice, w.index, part});
  }
  tbb::parallel_for(size_t(0), parts.size(), [&](size_t j) {
    const Part& q = parts[j];
    Reader& r = readers_.local();
    go_to(r, q.slice);
    r.rows.decode_part(r.tif.get(), q.index, q.part, prepared_[q.piece].stored.data());
  });
  for (Prepared& p : prepared_) p.ready = p.slice >= 0;
}

// Rows [y, y + rows) of slice z from the prepared pieces, as kept; false if they do not hold them
// all (then read_rows decodes them itself).
bool TiffSource::copy_prepared(uint32_t z, uint32_t y, uint32_t rows, uint8_t* dst) const {
  const size_t kept_row = size_t(format_.width) * voxel_size(format_.type);
  for (uint64_t r = y, end = uint64_t(y) + rows; r < end;) {
    const auto p = std::find_if(prepared_.begin(), prepared_.end(), [&](const Prepared& q) {
      return q.ready && q.slice == int64_t(z) && q.y0 <= r && r < uint64_t(q.y0) + q.rows;
    });
    if (p == prepared_.end()) return false;
    const uint64_t take = std::min<uint64_t>(end, uint64_t(p->y0) + p->rows) - r;
    const size_t row = p->stored.size() / p->rows;
    convert_samples({format_.sample, false}, p->stored.data() + size_t(r - p->y0) * row, size_t(take) * format_.width,
                    dst + size_t(r - y) * kept_row);
    r += take;
  }
  return true;
}

}  // namespace

std::unique_ptr<SlabSource> open_tiff_source(const std::string& path, const RawReadOptions& options) {
  return std::make_unique<TiffSource>(path, options);
}

}  // namespace sparsecast
