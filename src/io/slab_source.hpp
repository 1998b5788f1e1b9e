#pragma once
#include <memory>
#include <string>

#include "core/volume.hpp"
#include "io/raw_volume.hpp"

namespace sparsecast {

// A volume read front to back, z-slice by z-slice, so that converters never hold it whole.
// Read-only slices mapped straight from the input file (no copy); unmapped when destroyed.
class MappedSlices {
 public:
  virtual ~MappedSlices() = default;
  virtual const uint8_t* data() const = 0;
};

class SlabSource {
 public:
  virtual ~SlabSource() = default;
  // Slices [z, z + count) mapped from the file, for sources stored as plain voxels (raw); null
  // where the source cannot (compressed, tiled or converted data: use read_slices). Throws Error.
  virtual std::unique_ptr<MappedSlices> map_slices(uint32_t /*z*/, uint32_t /*count*/) { return nullptr; }
  virtual const VolumeInfo& info() const = 0;
  // Reads slices [z, z + count) into dst (count * W * H voxels, x fastest); throws Error.
  virtual void read_slices(uint32_t z, uint32_t count, uint8_t* dst) = 0;
  virtual std::string description() const = 0;
};

// Raw files: dims and type from the options or the name; size checked up front.
std::unique_ptr<SlabSource> open_raw_source(const std::string& path, const RawReadOptions& options);
// NRRD: attached or detached data, raw or gzip encoding (nrrd_source.cpp).
std::unique_ptr<SlabSource> open_nrrd_source(const std::string& path);
// TIFF: a multi-page file or a directory of single-page slices (tiff_source.cpp).
std::unique_ptr<SlabSource> open_tiff_source(const std::string& path);

// OpenVDB: the first float grid (or `grid`), its active-voxel bounding box (vdb_source.cpp).
std::unique_ptr<SlabSource> open_vdb_source(const std::string& path, const std::string& grid = "");

// Picks the reader by content: a .vdb file is OpenVDB, a directory is a TIFF stack, "NRRD000" starts a NRRD header,
// "II*\0" / "MM\0*" a TIFF; anything else is raw. Spacing from `options` overrides the file's
// when given (non-default).
std::unique_ptr<SlabSource> open_slab_source(const std::string& path, const RawReadOptions& options);

}  // namespace sparsecast
