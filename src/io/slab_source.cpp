#include "io/slab_source.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/checked.hpp"
#include "core/synth.hpp"
#include "util/error.hpp"

namespace sparsecast {
namespace {

class RawSource : public SlabSource {
 public:
  RawSource(const std::string& path, const RawReadOptions& options) : path_(path) {
    require_regular_file(path);
    const auto from_name = parse_raw_name(path);
    if (options.dims) info_.dims = *options.dims;
    else if (from_name) info_.dims = from_name->dims;
    else if (options.type) throw Error("raw input '" + path + "' needs --dims WxHxD (or a name like vol_256x256x256_uint8.raw)");
    else throw Error(unknown_format_message(path));
    if (options.type) info_.type = *options.type;
    else if (from_name) info_.type = from_name->type;
    else throw Error("raw input '" + path + "' needs --type uint8|uint16|int16|float32");
    info_.spacing = options.spacing;
    const std::string volume = format_dims(info_.dims) + " " + std::string(voxel_type_name(info_.type));
    // Checked: 4194304x2097152x2097152 uint8 is 2^64 bytes, which wrapped to 0 and matched an empty file.
    const uint64_t needed = checked::volume_bytes(info_.dims, info_.type, "'" + path + "': " + volume);
    std::error_code ec;
    const auto bytes = std::filesystem::file_size(path, ec);
    if (ec) throw Error("cannot read the size of '" + path + "'");
    if (bytes != needed)
      throw Error("'" + path + "' is " + std::to_string(bytes) + " bytes but " + volume + " needs " +
                  std::to_string(needed) + " bytes");
    file_ = std::fopen(path.c_str(), "rb");
    if (!file_) throw Error("cannot open '" + path + "': " + std::strerror(errno));
  }
  ~RawSource() override {
    if (file_) std::fclose(file_);
  }
  const VolumeInfo& info() const override { return info_; }
  std::string description() const override { return "raw " + path_; }

  bool reads_rows() const override { return true; }
  void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
    pread_rows(fileno(file_), path_, 0, info_, z, count, y, rows, dst);
  }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    pread_rows(fileno(file_), path_, 0, info_, z, count, 0, info_.dims[1], dst);
  }

 private:
  std::string path_;
  VolumeInfo info_;
  FILE* file_ = nullptr;
};

}  // namespace

std::string unknown_format_message(const std::string& path) {
  return "'" + path + "' is not a volume sparsecast recognises: by content it reads a brick file (.scv), NRRD, TIFF, "
         "BigTIFF or OME-TIFF, NIfTI-1/2 (.nii, .nii.gz), OpenVDB (.vdb), a Zarr v2/v3 array or OME-Zarr group "
         "(a directory), a directory of TIFF slices, or raw voxels given --dims WxHxD --type T (or a name like "
         "vol_256x256x256_uint8.raw)";
}

void pread_rows(int fd, const std::string& path, uint64_t data_offset, const VolumeInfo& info, uint32_t z,
                uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) {
  const size_t row = size_t(info.dims[0]) * voxel_size(info.type);
  const size_t slice = row * info.dims[1], bytes = row * rows;
  for (uint32_t k = 0; k < count; ++k) {
    const uint64_t offset = data_offset + slice * (z + k) + row * y;
    for (size_t done = 0; done < bytes;) {
      const ssize_t n = ::pread(fd, dst + done, bytes - done, off_t(offset + done));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw Error("'" + path + "' is truncated or unreadable at slice " + std::to_string(z + k));
      done += size_t(n);
    }
    dst += bytes;
  }
}

void refuse_plane_options(const RawReadOptions& options, const std::string& path, const std::string& is) {
  if (options.channel) throw Error("--channel selects a channel of an OME-TIFF, OME-Zarr or 5D NIfTI, and '" + path + "' " + is);
  if (options.timepoint)
    throw Error("--timepoint selects a timepoint of an OME-TIFF, an OME-Zarr or a 4D NIfTI, and '" + path + "' " + is);
}

std::unique_ptr<SlabSource> open_slab_source(const std::string& path, const RawReadOptions& options) {
  if (is_synth_spec(path)) return open_synth_source(path, options);
  if (is_zarr_path(path)) return open_zarr_source(path, options);
  if (options.level)
    throw Error("--level selects a dataset of an OME-Zarr multiscale, and '" + path + "' is not Zarr");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) return open_tiff_source(path, options);
  require_regular_file(path);  // before the fopen below, which a FIFO would block
  if (std::filesystem::path(path).extension() == ".vdb") {
    refuse_plane_options(options, path, "is a .vdb");
    return open_vdb_source(path);
  }
  uint8_t magic[8] = {};
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    const size_t n = std::fread(magic, 1, sizeof magic, f);
    std::fclose(f);
    // 42 is a classic TIFF, 43 a BigTIFF (64-bit offsets, as Fiji writes past 4 GiB).
    const auto version = [&](uint8_t v) {
      return (magic[0] == 'I' && magic[1] == 'I' && magic[2] == v && magic[3] == 0) ||
             (magic[0] == 'M' && magic[1] == 'M' && magic[2] == 0 && magic[3] == v);
    };
    const bool tiff = n >= 4 && (version(42) || version(43));
    if (tiff) return open_tiff_source(path, options);
    if (looks_like_nifti(path)) return open_nifti_source(path, options);
    refuse_plane_options(options, path, "is not a TIFF or a NIfTI");
    if (n >= 7 && std::memcmp(magic, "NRRD000", 7) == 0) return open_nrrd_source(path);
  }
  refuse_plane_options(options, path, "is not a TIFF or a NIfTI");
  return open_raw_source(path, options);
}

std::unique_ptr<SlabSource> open_raw_source(const std::string& path, const RawReadOptions& options) {
  return std::make_unique<RawSource>(path, options);
}

}  // namespace sparsecast
