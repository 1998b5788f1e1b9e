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

class SynthField {
 public:
  virtual ~SynthField() = default;
  // Fills one z-slice (dims[0] * dims[1] voxels of the chosen type, x fastest).
  virtual void fill_slice(uint32_t z, uint8_t* out) const = 0;
};
std::unique_ptr<SynthField> make_synth_field(const SynthOptions& options);

// Whole volume in memory (tests). Slices are filled in parallel.
DenseVolume synth_volume(const SynthOptions& options);

// Streams the volume to a raw file slab by slab (temp file + rename); calls progress(z_done).
void synth_to_raw(const SynthOptions& options, const std::string& path,
                  const std::function<void(uint32_t)>& progress = {});

}  // namespace sparsecast
