#pragma once
// The exact filter's copy of a dense one-channel volume (kSpecNeighbourTexels): texel (x, y, z)
// holds the volume's texels (x, y), (x1, y), (x, y1), (x1, y1) of slice z, where x1 = min(x + 1,
// d_x - 1) and y1 = min(y + 1, d_y - 1), as the four components of an RGBA texel of the volume's
// own kind (packed_image_format). A trilinear sample's eight texels are then two fetches, at
// slices z0 and z1 of its cell, instead of eight: on lavapipe every image read is a call, and the
// exact filter's frames on bench_peers' cases fall to 0.61-0.79x (the dense head's to 0.92x the
// linear filter's; docs/benchmarks.md). The values are the volume's, converted
// by the same UNORM or float rule, so the sample has the same bits. Four times the volume's bytes.
#include <cstdint>
#include <memory>

#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"

namespace sparsecast {

class NeighbourTexels {
 public:
  // The largest copy made (four times the volume's bytes): 256 M voxels of 8 bits.
  static constexpr uint64_t kMaxBytes = uint64_t(1) << 30;
  static uint64_t bytes(const VolumeInfo& info) { return 4 * info.byte_size(); }
  // Whether the device reads the copy's format as a storage image and it is at most kMaxBytes.
  static bool possible(const gpu::Context& context, const VolumeInfo& info);

  // From the volume's voxels as stored in memory (Int16 biased by +32768 as the volume image is;
  // the caller has replaced non-finite Float32 voxels, as for the volume image). Waits.
  NeighbourTexels(gpu::Context& context, const DenseVolume& volume);
  VkImageView view() const { return image_->view(); }

 private:
  std::unique_ptr<gpu::Image> image_;
};

// Slices [z0, z0 + count) of the copy, tightly packed (4 texels of voxel_size(info.type) bytes
// each), from the volume's voxels `voxels` (x fastest, as DenseVolume stores them) into `dst`.
void pack_neighbour_texels(const VolumeInfo& info, const uint8_t* voxels, uint32_t z0, uint32_t count, uint8_t* dst);

}  // namespace sparsecast
