#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "core/volume.hpp"

namespace sparsecast {

// Deterministic synthetic volumes. Every voxel's value is a pure function of (x, y, z, seed), so
// a volume can be produced slice by slice without ever holding it whole, and the same seed gives
// the same bytes on every machine (no std distributions, whose output is implementation-defined).
// Heart: a pig-heart-like organ (issue 5's test case): a thick-walled, box-filling body with four
// chambers of low-valued "blood", textured tissue, empty space around; 60-70 % of 64x32x32 bricks
// are occupied under an opaque tissue transfer function (ramp from 0.35 of the range).
enum class SynthShape { Shells, Blobs, Noise, Heart };
SynthShape parse_synth_shape(const std::string& name);

struct SynthOptions {
  SynthShape shape = SynthShape::Shells;
  Dims dims{64, 64, 64};
  VoxelType type = VoxelType::UInt8;
  uint64_t seed = 1;
  double occupancy = 0.05;  // Blobs: target fraction of non-zero voxels
};

// Thread-safe: any rows of any slices may be filled from several threads at once.
class SynthField {
 public:
  virtual ~SynthField() = default;
  // Fills row y of slice z (dims[0] voxels of the chosen type).
  virtual void fill_row(uint32_t y, uint32_t z, uint8_t* out) const = 0;
  // Fills one z-slice (dims[0] * dims[1] voxels of the chosen type, x fastest).
  void fill_slice(uint32_t z, uint8_t* out) const;

 protected:
  explicit SynthField(const SynthOptions& o) : dims_(o.dims), row_bytes_(size_t(o.dims[0]) * voxel_size(o.type)) {}

 private:
  Dims dims_;
  size_t row_bytes_;
};
std::unique_ptr<SynthField> make_synth_field(const SynthOptions& options);

// A synthetic volume named as an input, "synth:SHAPE:WxHxD[:TYPE][:seed=N][:occupancy=F]" (e.g.
// "synth:heart:8192x8192x8192:uint8"; type uint8 unless given): is_synth_spec says whether a
// path is one (the "synth:" prefix), parse_synth_spec reads it or throws one line naming the part.
bool is_synth_spec(const std::string& path);
SynthOptions parse_synth_spec(const std::string& spec);
// The spec of `options`, as parse_synth_spec reads it back (the converter's "source").
std::string synth_spec(const SynthOptions& options);
// parse_synth_spec's line for a bad spec, "" for a good one or a path that is no spec (a CLI check).
std::string synth_spec_error(const std::string& input);

// Whole volume in memory (tests). Slices are filled in parallel.
DenseVolume synth_volume(const SynthOptions& options);

// Streams the volume to a raw file slab by slab (temp file + rename); calls progress(z_done).
void synth_to_raw(const SynthOptions& options, const std::string& path,
                  const std::function<void(uint32_t)>& progress = {});

}  // namespace sparsecast
