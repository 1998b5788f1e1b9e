#pragma once
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "util/error.hpp"
#include "core/channel.hpp"
#include "core/volume.hpp"
#include "io/raw_volume.hpp"

namespace sparsecast {

namespace zarr {
class ChunkStore;  // io/chunk_store.hpp
}

// A volume read front to back, z-slice by z-slice, so that converters never hold it whole.
class SlabSource {
 public:
  virtual ~SlabSource() = default;
  // Sources stored as plain voxels (raw, raw NRRD) can read any rows of any slices, in any order
  // and from several threads at once; the others (compressed, tiled, converted data) are read
  // front to back with read_slices only.
  virtual bool reads_rows() const { return false; }
  // Rows [y, y + rows) of slices [z, z + count) into dst, slice after slice (x fastest). Only
  // where reads_rows(); throws Error.
  virtual void read_rows(uint32_t /*z*/, uint32_t /*count*/, uint32_t /*y*/, uint32_t /*rows*/, uint8_t* /*dst*/) {
    throw Error("internal error: this input cannot be read by rows");
  }
  // Rows [y, y + rows) of slices [z, z + count) are what read_rows is asked for next, by several
  // threads: a source whose rows come in larger pieces (rows of TIFF tiles) may decode those now,
  // once, in parallel, and copy from them until the next call. Never called while read_rows runs.
  virtual void prepare_rows(uint32_t /*z*/, uint32_t /*count*/, uint32_t /*y*/, uint32_t /*rows*/) {}
  virtual const VolumeInfo& info() const = 0;
  // Reads slices [z, z + count) into dst (count * W * H voxels, x fastest); throws Error.
  virtual void read_slices(uint32_t z, uint32_t count, uint8_t* dst) = 0;
  virtual std::string description() const = 0;
  // What the format said beyond dims, type, spacing and origin (orientation matrices, units, a
  // scaling that was applied, the OME axes): a JSON object kept as "source_metadata" in the .scv
  // metadata; `notes` (an array of strings), when present, are printed by `info`.
  virtual nlohmann::json metadata() const { return nlohmann::json::object(); }
  // The channels of the input (OME-TIFF SizeC, the c axis of an OME-Zarr, dim[5] of NIfTI vector
  // data), whichever one this source reads: opened with options.channel = c it reads channel c,
  // without it channel 0. channel_display() has channel_count() entries, what the file says about
  // each (names, colours, windows; default entries where it says nothing).
  virtual uint32_t channel_count() const { return 1; }
  virtual std::vector<ChannelDisplay> channel_display() const { return std::vector<ChannelDisplay>(channel_count()); }
};

// read_rows for sources of plain voxels at data_offset in the file open as fd: one pread per
// slice (a partial read is retried; end of file or an error throws, naming path and slice).
void pread_rows(int fd, const std::string& path, uint64_t data_offset, const VolumeInfo& info, uint32_t z,
                uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst);

// Raw files: dims and type from the options or the name; size checked up front.
std::unique_ptr<SlabSource> open_raw_source(const std::string& path, const RawReadOptions& options);
// NRRD: attached or detached data, raw or gzip encoding (nrrd_source.cpp).
std::unique_ptr<SlabSource> open_nrrd_source(const std::string& path);
// TIFF: a multi-page file (classic or BigTIFF, OME-TIFF with `options.channel`, default 0) or a
// directory of single-page slices (tiff_source.cpp). Only `options.channel` is used.
std::unique_ptr<SlabSource> open_tiff_source(const std::string& path, const RawReadOptions& options = {});

// NIfTI-1 and NIfTI-2: a single .nii file, plain or gzip (.nii.gz), 2D to 5D (nifti_source.cpp).
// `options.timepoint` picks the volume of a 4D file (default 0); `options.channel` the vector
// component (dim[5], the channels) of a 5D file, and is refused where dim[5] is 1.
std::unique_ptr<SlabSource> open_nifti_source(const std::string& path, const RawReadOptions& options = {});
// True when `path` is named .nii / .nii.gz or starts (after gunzip) with a NIfTI-1/2 header magic.
bool looks_like_nifti(const std::string& path);

// OpenVDB: the first float grid (or `grid`), its active-voxel bounding box (vdb_source.cpp).
std::unique_ptr<SlabSource> open_vdb_source(const std::string& path, const std::string& grid = "");

// Zarr: a v2 (.zarray) or v3 (zarr.json, sharding_indexed included) array, or an OME-Zarr 0.4 / 0.5
// multiscale group, whose `options.level` (default 0) is read; `options.channel` and `timepoint`
// pick the c and t axes (default 0; zarr_open.cpp, zarr_source.cpp). The group's `omero.channels`
// give the channels' labels, colours, windows and "active".
// `path` may be an http:// or https:// URL (io/chunk_store.hpp: read through libcurl).
std::unique_ptr<SlabSource> open_zarr_source(const std::string& path, const RawReadOptions& options);
// The same, with the keys read from `store` (tests and the fuzzer give a fake transport's).
std::unique_ptr<SlabSource> open_zarr_source(std::shared_ptr<zarr::ChunkStore> store, const std::string& path,
                                             const RawReadOptions& options);
// A directory holding .zarray, .zgroup, .zattrs or zarr.json, one of those files, or a URL.
bool is_zarr_path(const std::string& path);

// A synthetic volume, "synth:SHAPE:WxHxD[:TYPE][:seed=N][:occupancy=F]" (core/synth.hpp), generated
// row by row where it is read (synth_source.cpp): any rows, from several threads. Only spacing is
// taken from `options`; --dims, --type and the plane options are refused.
std::unique_ptr<SlabSource> open_synth_source(const std::string& spec, const RawReadOptions& options);

// Throws an Error saying that `path` "is" what `is` says (e.g. "is not a TIFF") when `options` picks
// OME-TIFF planes (--channel, --timepoint): other inputs have none to pick (NIfTI checks its own).
void refuse_plane_options(const RawReadOptions& options, const std::string& path, const std::string& is);

// The one line for a file of no format sparsecast reads (no magic it knows, no raw dimensions
// given or in its name), naming the formats it recognises.
std::string unknown_format_message(const std::string& path);

// Picks the reader by content: a name starting "synth:" is a synthetic volume (open_synth_source; a
// file of such a name is reached as ./synth:...), a .vdb file is OpenVDB, a directory with Zarr metadata is Zarr, another
// directory is a TIFF stack, "NRRD000" starts a NRRD header, "II*\0" / "MM\0*" a TIFF and "II+\0" /
// "MM\0+" a BigTIFF, a NIfTI magic (or a .nii/.nii.gz name) a NIfTI; anything else is raw. Spacing
// from `options` overrides the file's when given (non-default); `options.channel` is for OME-TIFFs
// and Zarr, `timepoint` for OME-TIFFs, Zarr and 4D NIfTI files, `level` for Zarr only.
std::unique_ptr<SlabSource> open_slab_source(const std::string& path, const RawReadOptions& options);

}  // namespace sparsecast
