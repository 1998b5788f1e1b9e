// NIfTI-1 (348-byte header, magic "n+1") and NIfTI-2 (540-byte header, "n+2"), single-file .nii,
// plain or gzip (.nii.gz; gzip is told by its magic 1f 8b, not by the name). The voxels are
// streamed slab by slab: plain files by pread at vox_offset (any rows, any thread), gzip files
// sequentially through zlib, a chunk of at most 1 MiB of samples at a time, so memory is bounded.
//
// The two headers are fixed-layout structs, decoded field by field in either byte order (told by
// sizeof_hdr, 348/540 or byte-swapped) by nifti_header.cpp rather than by libnifti2: its
// nifti_image_read also reads and allocates the header extensions from their (hostile) sizes,
// accepts ANALYZE 7.5 headers without a magic, and is not built with the fuzzer's sanitizers, so
// an out-of-bounds read inside it would go unseen by fuzz_nifti_header. We need only the fixed
// fields. (At debug level 0 it is quiet and refused a truncated header when tried.)
//
// Every number in the header is hostile until checked: sizes and offsets go through
// core/checked.hpp, the data must lie inside the file (plain) or fit what the compressed bytes can
// hold (gzip, deflate expands at most 1032:1) before anything is read.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <memory>
#include <optional>
#include <vector>

#include <fmt/format.h>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/nifti_header.hpp"
#include "io/sample_format.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

using nifti::Header;
using nifti::version_of;

constexpr uint64_t kMaxDeflateRatio = 1032;  // zlib's FAQ: deflate's largest expansion
constexpr size_t kChunkBytes = size_t(1) << 20;  // samples read and converted at a time

std::string number(double v) { return fmt::format("{}", v); }

struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};
struct GzCloser {
  void operator()(gzFile_s* gz) const { gzclose(gz); }
};

// Reads up to `bytes` from the gzip stream; returns how many (fewer only at its end or on error).
size_t gz_read_full(gzFile gz, uint8_t* dst, size_t bytes) {
  size_t done = 0;
  while (done < bytes) {
    const int n = gzread(gz, dst + done, unsigned(std::min<size_t>(bytes - done, kChunkBytes)));
    if (n <= 0) break;
    done += size_t(n);
  }
  return done;
}

class NiftiSource : public SlabSource {
 public:
  NiftiSource(const std::string& path, const RawReadOptions& options) : path_(path) {
    const std::string where = "'" + path + "'";
    require_regular_file(path);
    fd_.fd = ::open(path.c_str(), O_RDONLY);
    if (fd_.fd < 0) throw Error("cannot open " + where + ": " + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd_.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw Error(where + " is not a regular file");
    const uint64_t file_size = uint64_t(st.st_size);
    uint8_t magic[2] = {0, 0};
    gzip_ = ::pread(fd_.fd, magic, 2, 0) == 2 && magic[0] == 0x1f && magic[1] == 0x8b;

    // The header: 348 bytes first (all of NIfTI-1, and sizeof_hdr tells a NIfTI-2), then the rest
    // of a NIfTI-2, so that a gzip stream stands exactly at the header's end afterwards.
    std::vector<uint8_t> head(540);
    size_t got = 0;
    if (gzip_) {
      gz_.reset(gzdopen(fd_.fd, "rb"));
      if (!gz_) throw Error("cannot open the gzip stream of " + where);
      fd_.fd = -1;  // owned by gz_ now
      got = gz_read_full(gz_.get(), head.data(), 348);
      bool big = false;
      if (got >= 4 && version_of(head.data(), big) == 2) got += gz_read_full(gz_.get(), head.data() + got, 540 - got);
    } else {
      const ssize_t n = ::pread(fd_.fd, head.data(), head.size(), 0);
      got = n > 0 ? size_t(n) : 0;
    }
    if (got < 4) throw Error(where + ": truncated NIfTI header (" + std::to_string(got) + " bytes)");
    h_ = nifti::decode(head.data(), got, where);
    const std::string v = "NIfTI-" + std::to_string(h_.version);

    const auto type = nifti::sample_type(h_.datatype);
    if (!type)
      throw Error(where + ": " + v + " datatype " + std::to_string(h_.datatype) + " (" + nifti::datatype_name(h_.datatype) +
                  ") is not supported (uint8, int8, uint16, int16, uint32, int32, float32 and float64 are)");
    format_ = SampleFormat{*type, h_.big_endian};

    // Dimensions: dim[0] axes, x y z t, then axes 5..7 that must be 1. Sizes beyond dim[0] are unused.
    const int64_t nd = h_.dim[0];
    if (nd < 2 || nd > 7)
      throw Error(where + ": " + v + " dim[0] = " + std::to_string(nd) +
                  " (only 2D to 5D volumes are supported: dim[0] 2..7, axes past the 5th of size 1)");
    for (int64_t i = 1; i <= nd; ++i)
      if (h_.dim[i] < 1)
        throw Error(where + ": " + v + " dim[" + std::to_string(i) + "] = " + std::to_string(h_.dim[i]) +
                    " (each size must be >= 1)");
    // dim[5] is the vector (channel) axis: NIFTI_INTENT_VECTOR data, or any 5D file, stores the
    // components after the timepoints (x fastest, then y, z, t, component).
    for (int64_t i = 6; i <= nd; ++i)
      if (h_.dim[i] != 1)
        throw Error(where + ": " + v + " dim[" + std::to_string(i) + "] = " + std::to_string(h_.dim[i]) +
                    " (axes past the 5th, the vector components, must have size 1)");
    const uint64_t components = nd >= 5 ? uint64_t(h_.dim[5]) : 1;
    if (options.channel && components == 1)
      throw Error("--channel selects a channel of an OME-TIFF, OME-Zarr or 5D NIfTI, and " + where +
                  " is a NIfTI file without a vector axis (dim[5] = 1: no channels)");
    if (options.channel && *options.channel >= components)
      throw Error(where + ": --channel " + std::to_string(*options.channel) + " does not exist (the " + v +
                  " file has " + std::to_string(components) + " vector components in dim[5], 0.." +
                  std::to_string(components - 1) + ")");
    if (!options.channel && components > kMaxChannels)
      throw Error(where + ": " + v + " dim[5] = " + std::to_string(components) + " vector components; a brick file "
                  "holds at most " + std::to_string(kMaxChannels) + " channels (--channel N converts one)");
    components_ = components;
    channel_ = options.channel.value_or(0);
    picked_ = options.channel.has_value();
    for (int a = 0; a < 3; ++a)
      info_.dims[a] = a + 1 <= nd ? checked::to_u32(uint64_t(h_.dim[a + 1]), where + ": " + v + " dim[" +
                                                                                   std::to_string(a + 1) + "]")
                                  : 1;
    timepoints_ = nd >= 4 ? uint64_t(h_.dim[4]) : 1;
    if (options.timepoint && *options.timepoint >= timepoints_)
      throw Error(where + ": --timepoint " + std::to_string(*options.timepoint) + " does not exist (the " + v +
                  " file has " + std::to_string(timepoints_) + " timepoint" + (timepoints_ == 1 ? "" : "s") + ", 0.." +
                  std::to_string(timepoints_ - 1) + ")");
    timepoint_ = options.timepoint.value_or(0);

    // Scaling per the spec: slope 0 (or NaN) means none; slope 1 with intercept 0 changes nothing.
    // An infinite slope is no scaling either, as nibabel reads it (said in the notes).
    if (std::isinf(h_.scl_slope)) notes_.push_back("scl_slope " + number(h_.scl_slope) + " is not finite: not applied");
    scaled_ = std::isfinite(h_.scl_slope) && h_.scl_slope != 0 && !(h_.scl_slope == 1 && h_.scl_inter == 0);
    if (scaled_ && !std::isfinite(h_.scl_inter))
      throw Error(where + ": " + v + " scl_inter " + number(h_.scl_inter) + " is not finite (scl_slope " +
                  number(h_.scl_slope) + ")");
    info_.type = scaled_ ? VoxelType::Float32 : voxel_type_for(*type);

    // Sizes: the product of the header's sizes is what wraps (2^31 cubed), so every one is checked.
    const std::string sizes = where + ": " + v + " sizes " + format_dims(info_.dims);
    checked::volume_bytes(info_.dims, info_.type, sizes);
    const uint64_t ss = sample_size(*type);
    row_bytes_ = checked::mul(info_.dims[0], ss, sizes);
    slice_bytes_ = checked::mul(row_bytes_, info_.dims[1], sizes);
    volume_bytes_ = checked::mul(slice_bytes_, info_.dims[2], sizes);

    // vox_offset: an integral byte offset past the header. NIfTI-1 stores it as a float.
    if (!h_.vox_bytes)
      throw Error(where + ": " + v + " vox_offset " + number(h_.vox_offset) + " is not a byte offset past the " +
                  std::to_string(h_.size) + "-byte header");
    const uint64_t vox_offset = *h_.vox_bytes;
    // The chosen volume: timepoint < timepoints_ <= 2^63, each product checked.
    // Volume (t, c) is the (c * T + t)-th: both below their counts (<= 2^15 each in NIfTI-1,
    // checked products in NIfTI-2).
    const uint64_t volume_index = checked::add(checked::mul(channel_, timepoints_, sizes), timepoint_, sizes);
    data_offset_ = checked::add(vox_offset, checked::mul(volume_index, volume_bytes_, sizes), sizes + ": data offset");
    // The data of every timepoint, whichever is read: a dim[4] beyond the file is a file shorter
    // than its header says, not a 3D file.
    const uint64_t all_bytes = checked::mul(checked::mul(timepoints_, components_, sizes), volume_bytes_,
                                            sizes + " x " + std::to_string(timepoints_) + " x " +
                                                std::to_string(components_));
    const uint64_t data_end = checked::add(vox_offset, all_bytes, sizes + ": data end");
    if (gzip_) {
      if (checked::ceil_div(data_end, kMaxDeflateRatio) > file_size)
        throw Error(where + " is truncated: its NIfTI data needs " + std::to_string(data_end) +
                    " bytes decompressed, more than its " + std::to_string(file_size) +
                    " compressed bytes can hold (deflate expands at most 1032:1)");
      // To the data: bounded by the check above, so this ends after at most 1032 x the file size.
      std::vector<uint8_t> skip(kChunkBytes);
      for (uint64_t at = h_.size; at < data_offset_;) {
        const size_t n = gz_read_full(gz_.get(), skip.data(), size_t(std::min<uint64_t>(skip.size(), data_offset_ - at)));
        if (n == 0)
          throw Error(where + " is truncated: its gzip stream ends after " + std::to_string(at) +
                      " bytes, before the NIfTI data at offset " + std::to_string(data_offset_));
        at += n;
      }
    } else {
      if (vox_offset > file_size)
        throw Error(where + ": " + v + " vox_offset " + std::to_string(vox_offset) + " is beyond the end of the file (" +
                    std::to_string(file_size) + " bytes)");
      if (!checked::within(data_offset_, volume_bytes_, file_size))
        throw Error(where + " is truncated: its NIfTI data needs " + std::to_string(volume_bytes_) +
                    " bytes at offset " + std::to_string(data_offset_) + ", the file has " +
                    std::to_string(file_size > data_offset_ ? file_size - data_offset_ : 0) + " there");
      if (data_end > file_size)
        throw Error(where + " is truncated: its " + std::to_string(timepoints_) + " timepoints (dim[4])" +
                    (components_ > 1 ? " x " + std::to_string(components_) + " components (dim[5])" : "") + " need " +
                    std::to_string(all_bytes) + " bytes at offset " + std::to_string(vox_offset) + ", the file has " +
                    std::to_string(file_size - vox_offset) + " there");
    }
    spatial(where, v);
    describe(v);
  }

  const VolumeInfo& info() const override { return info_; }
  std::string description() const override {
    return "nifti-" + std::to_string(h_.version) + (gzip_ ? " gzip " : " raw ") + path_;
  }
  nlohmann::json metadata() const override { return meta_; }
  uint32_t channel_count() const override { return picked_ ? 1 : uint32_t(components_); }
  bool reads_rows() const override { return !gzip_; }

  // Offsets: z + k < dims[2] and y + rows <= dims[1], so each is below data_offset_ + volume_bytes_,
  // which was checked to lie within the file.
  void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
    if (gzip_) throw Error("internal error: gzip NIfTI data must be read in order");
    const size_t out_row = size_t(info_.dims[0]) * voxel_size(info_.type);
    std::vector<uint8_t> chunk(std::min<uint64_t>(kChunkBytes, row_bytes_ * rows));
    for (uint32_t k = 0; k < count; ++k) {
      const uint64_t offset = data_offset_ + slice_bytes_ * (z + k) + row_bytes_ * y;
      const uint64_t bytes = row_bytes_ * rows;
      read_plain(offset, bytes, chunk, dst + out_row * rows * k, z + k);
    }
  }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    if (!gzip_) return read_rows(z, count, 0, info_.dims[1], dst);
    if (z != next_z_) throw Error("internal error: gzip NIfTI data must be read in order");
    const size_t ss = sample_size(format_.type), out = voxel_size(info_.type);
    const uint64_t bytes = slice_bytes_ * count;
    std::vector<uint8_t> chunk(std::min<uint64_t>(kChunkBytes, bytes));
    for (uint64_t done = 0; done < bytes;) {
      const size_t want = size_t(std::min<uint64_t>(chunk.size(), bytes - done));
      const size_t got = gz_read_full(gz_.get(), chunk.data(), want);
      if (got != want)
        throw Error("'" + path_ + "' is truncated or corrupt: its gzip data ends at slice " +
                    std::to_string(z + (done + got) / slice_bytes_));
      convert(chunk.data(), want / ss, dst + done / ss * out);
      done += want;
    }
    next_z_ = z + count;
  }

 private:
  // `bytes` of samples at `offset` into dst, converted, a chunk at a time (kChunkBytes is a
  // multiple of every sample size, so no sample is split).
  void read_plain(uint64_t offset, uint64_t bytes, std::vector<uint8_t>& chunk, uint8_t* dst, uint32_t slice) const {
    const size_t ss = sample_size(format_.type), out = voxel_size(info_.type);
    for (uint64_t done = 0; done < bytes;) {
      const size_t want = size_t(std::min<uint64_t>(chunk.size(), bytes - done));
      for (size_t got = 0; got < want;) {
        const ssize_t n = ::pread(fd_.fd, chunk.data() + got, want - got, off_t(offset + done + got));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) throw Error("'" + path_ + "' is truncated or unreadable at slice " + std::to_string(slice));
        got += size_t(n);
      }
      convert(chunk.data(), want / ss, dst + done / ss * out);
      done += want;
    }
  }
  void convert(const uint8_t* src, size_t count, uint8_t* dst) const {
    if (!scaled_) return convert_samples(format_, src, count, dst);
    if (const auto x = convert_samples_scaled(format_, src, count, h_.scl_slope, h_.scl_inter, dst))
      throw Error("'" + path_ + "': scl_slope " + number(h_.scl_slope) + " and scl_inter " + number(h_.scl_inter) +
                  " scale the stored value " + number(*x) + " to " + number(h_.scl_slope * *x + h_.scl_inter) +
                  ", beyond float32 (at most 3.4e38 in magnitude): refused");
  }

  // Spacing from pixdim[1..3], origin from the sform (else the qform) translation.
  void spatial(const std::string& where, const std::string& v) {
    for (int a = 0; a < 3; ++a) {
      const double d = std::fabs(h_.pixdim[a + 1]);
      if (!std::isfinite(d))
        throw Error(where + ": " + v + " pixdim[" + std::to_string(a + 1) + "] = " + number(h_.pixdim[a + 1]) +
                    " is not a finite spacing");
      if (d == 0) notes_.push_back("pixdim[" + std::to_string(a + 1) + "] is 0: spacing 1 used on " + "xyz"[a]);
      info_.spacing[a] = d == 0 ? 1.0 : d;
    }
    Vec3 origin{0, 0, 0};
    if (h_.sform_code > 0) origin = {h_.srow[0][3], h_.srow[1][3], h_.srow[2][3]};
    else if (h_.qform_code > 0) origin = {h_.qoffset[0], h_.qoffset[1], h_.qoffset[2]};
    for (int a = 0; a < 3; ++a)
      if (!std::isfinite(origin[a]))
        throw Error(where + ": " + v + " " + (h_.sform_code > 0 ? "srow" : "qoffset") + " translation " +
                    number(origin[a]) + " is not finite");
    // NIfTI's translation is the centre of voxel (0, 0, 0); the .scv origin is its corner, half a
    // voxel before along each axis (as stored: the orientation matrices are in the metadata).
    info_.origin = origin - 0.5 * info_.spacing;
  }

  // The qform's 4x4 matrix from the quaternion (the NIfTI-1 spec, "method 2"), pixdim and qfac.
  nlohmann::json qform_matrix() const {
    const double b = h_.quatern[0], c = h_.quatern[1], d = h_.quatern[2];
    double a = 1.0 - (b * b + c * c + d * d);
    a = a > 0 ? std::sqrt(a) : 0;
    const double qfac = h_.pixdim[0] < 0 ? -1 : 1;
    const double R[3][3] = {{a * a + b * b - c * c - d * d, 2 * b * c - 2 * a * d, 2 * b * d + 2 * a * c},
                            {2 * b * c + 2 * a * d, a * a + c * c - b * b - d * d, 2 * c * d - 2 * a * b},
                            {2 * b * d - 2 * a * c, 2 * c * d + 2 * a * b, a * a + d * d - c * c - b * b}};
    const double s[3] = {info_.spacing[0], info_.spacing[1], info_.spacing[2] * qfac};
    nlohmann::json m = nlohmann::json::array();
    for (int r = 0; r < 3; ++r) m.push_back({R[r][0] * s[0], R[r][1] * s[1], R[r][2] * s[2], h_.qoffset[r]});
    m.push_back({0, 0, 0, 1});
    return m;
  }

  void describe(const std::string& v) {
    const std::string from = std::string(sample_type_name(format_.type));
    if (scaled_)
      notes_.push_back("scl_slope " + number(h_.scl_slope) + " and scl_inter " + number(h_.scl_inter) +
                       " applied: " + from + " stored as float32");
    else if (format_.type == SampleType::U32 || format_.type == SampleType::I32)
      notes_.push_back(from + " stored as float32 (exact up to 2^24)");
    else if (format_.type == SampleType::F64)
      notes_.push_back("float64 stored as float32 (rounded to nearest)");
    else if (format_.type == SampleType::I8)
      notes_.push_back("int8 stored as int16 (exact)");
    if (timepoints_ > 1)
      notes_.push_back("timepoint " + std::to_string(timepoint_) + " of " + std::to_string(timepoints_) +
                       " converted" + (timepoint_ == 0 ? " (--timepoint T picks another)" : ""));
    if (components_ > 1)
      notes_.push_back(picked_ ? "vector component " + std::to_string(channel_) + " of " + std::to_string(components_) +
                                     " (dim[5]) converted"
                               : std::to_string(components_) + " vector components (dim[5]) as channels" +
                                     (h_.intent_code == 1007 ? " (NIFTI_INTENT_VECTOR)" : ""));
    const std::string unit = nifti::space_unit(h_.xyzt_units);
    notes_.push_back(unit.empty() ? "spatial units unknown (xyzt_units " + std::to_string(h_.xyzt_units) +
                                        "): spacing and origin as stored"
                                  : "spacing and origin in " + unit + ", as stored");
    if (h_.sform_code > 0 || h_.qform_code > 0)
      notes_.push_back(std::string("origin from the ") + (h_.sform_code > 0 ? "sform" : "qform") +
                       "; voxels kept in stored order (i fastest is x), the orientation matrices are in "
                       "source_metadata");
    nlohmann::json srow = nlohmann::json::array();
    for (const auto& r : h_.srow) srow.push_back({r[0], r[1], r[2], r[3]});
    srow.push_back({0, 0, 0, 1});
    meta_ = {{"format", v},
             {"compression", gzip_ ? "gzip" : "none"},
             {"byte_order", h_.big_endian ? "big" : "little"},
             {"datatype", from},
             {"datatype_code", h_.datatype},
             {"dim", h_.dim},
             {"pixdim", h_.pixdim},
             {"vox_offset", h_.vox_offset},
             {"xyzt_units", h_.xyzt_units},
             {"spatial_units", nifti::space_unit(h_.xyzt_units)},
             {"intent_code", h_.intent_code},
             {"scl_slope", h_.scl_slope},
             {"scl_inter", h_.scl_inter},
             {"scaling_applied", scaled_},
             {"timepoint", timepoint_},
             {"timepoints", timepoints_},
             {"qform_code", h_.qform_code},
             {"sform_code", h_.sform_code},
             {"quatern_bcd", h_.quatern},
             {"qoffset", h_.qoffset},
             {"qfac", h_.pixdim[0] < 0 ? -1 : 1},
             {"qform_matrix", qform_matrix()},
             {"sform_matrix", srow},
             {"origin_from", h_.sform_code > 0 ? "sform" : h_.qform_code > 0 ? "qform" : "none"},
             {"notes", notes_}};
    if (!h_.descrip.empty()) meta_["descrip"] = h_.descrip;
    if (components_ > 1) {  // only then: a 3D/4D file's metadata stays as before
      meta_["components"] = components_;
      if (picked_) meta_["component"] = channel_;
    }
  }

  std::string path_;
  Header h_;
  SampleFormat format_;
  VolumeInfo info_;
  bool gzip_ = false, scaled_ = false;
  uint64_t timepoints_ = 1, timepoint_ = 0;
  uint64_t components_ = 1, channel_ = 0;  // dim[5] (vector components: the channels) and the one read
  bool picked_ = false;                    // --channel given: this source is that one channel
  uint64_t row_bytes_ = 0, slice_bytes_ = 0, volume_bytes_ = 0, data_offset_ = 0;
  std::vector<std::string> notes_;
  nlohmann::json meta_;
  Fd fd_;
  std::unique_ptr<gzFile_s, GzCloser> gz_;
  uint32_t next_z_ = 0;
};

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

}  // namespace

bool looks_like_nifti(const std::string& path) {
  if (ends_with(path, ".nii") || ends_with(path, ".nii.gz")) return true;
  uint8_t head[348] = {};
  size_t n = 0;
  if (gzFile gz = gzopen(path.c_str(), "rb")) {  // reads a file without the gzip magic as it is
    n = gz_read_full(gz, head, sizeof head);
    gzclose(gz);
  }
  bool big = false;
  const int version = n >= 12 ? version_of(head, big) : 0;
  if (version == 1) return n == 348 && (std::memcmp(head + 344, "n+1", 4) == 0 || std::memcmp(head + 344, "ni1", 4) == 0);
  if (version == 2) return std::memcmp(head + 4, "n+2", 4) == 0 || std::memcmp(head + 4, "ni2", 4) == 0;
  return false;
}

std::unique_ptr<SlabSource> open_nifti_source(const std::string& path, const RawReadOptions& options) {
  return std::make_unique<NiftiSource>(path, options);
}

}  // namespace sparsecast
