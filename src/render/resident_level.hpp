#pragma once
// ResidentLevel: one pyramid level of a sparse volume on the device, in partially resident
// images whose page shape is the level's brick shape. The level drawn may be split along z into
// several images (VolumeSplit: each image but the last keeps one more slice, the first slice of
// the image above, so that trilinear samples never straddle two images); a stand-in is one
// image. It binds, writes, unbinds and reads back the bricks it is handed, with texels prepared
// by prepare_image_texels; which bricks, and reading them from a file, is the streaming room's
// (stream/sparse_volume.hpp). render/ includes nothing from io/.
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "core/voxel_type.hpp"
#include "gpu/context.hpp"
#include "gpu/sparse_image.hpp"
#include "maps/residency.hpp"

namespace sparsecast {

// The image format of a volume of this type (R8/R16 unorm, R32 float).
VkFormat volume_image_format(VoxelType type);
// The format of 2 or 4 (3 padded to 4) of those texels in one: RG or RGBA of the same kind.
VkFormat packed_image_format(VoxelType type, uint32_t components);

// What the volume images hold for a brick's voxels as a file stores them: int16 biased by +32768
// (R16_UNORM, see texel_value), non-finite floats replaced by the file's finite min/max
// (replace_non_finite), as the dense path uploads them.
void prepare_image_texels(VoxelType type, std::vector<uint8_t>& voxels, double value_min, double value_max);

// How bricks reach the pages: written through the mapping (direct) where the device's start-up
// probe passes (gpu::SparseImage::probe_direct_writes), else copied through a staging buffer.
struct UploadPath {
  bool direct = false;
  bool release_host_pages = false;  // drop our second mapping of written pages (RSS counts them once)
  static UploadPath probe(gpu::Context& context, VoxelType type, bool allow_direct);
};

// Gives the texels of the k-th brick of a write() list: a pointer to them (decoded ahead, or read
// into `scratch` by the call), or null when the brick cannot be had (its pages are left unwritten;
// the caller unbinds it). Called from several threads at once, each k once.
using TexelSource = std::function<const std::vector<uint8_t>*(size_t k, std::vector<uint8_t>& scratch)>;

class ResidentLevel {
 public:
  // `level`: the pyramid level it holds (a level-l texel is 2^l texels of level 0).
  // `channels` > 1 (issue 28): that many drawn channels stacked along z in one image (no split),
  // channel c from slice c * stacked_depth() (the level's depth rounded up to whole bricks, so that
  // every channel starts on a page); brick slot c N + b (N = bricks.brick_count()) is channel c's
  // brick b in every call below.
  ResidentLevel(gpu::Context& context, VoxelType type, uint32_t level, const BrickGrid& bricks, const VolumeSplit& split,
                UploadPath path, uint32_t channels = 1);
  uint32_t channels() const { return channels_; }
  uint32_t stacked_depth() const { return bricks_.count[2] * bricks_.brick[2]; }

  uint32_t level() const { return level_; }

  const BrickGrid& bricks() const { return bricks_; }
  const VolumeSplit& split() const { return split_; }
  uint32_t images() const { return uint32_t(images_.size()); }
  VkImageView view(uint32_t image) const { return images_[image]->view(); }
  bool direct_upload() const { return path_.direct; }

  // Binds (unbinds) the pages of these bricks in every image that holds a part of them. Each
  // page bound or unbound asks gpu::Context::sparse_pages_allowed first, so that lavapipe never
  // maps past vm.max_map_count (it faults there): bind binds the bricks in the list's order
  // while the mappings allow and returns the rest, unbound (empty where all fit); unbind throws
  // Error where they do not (a viewer's re-plan unbinds before it binds; lavapipe's unbound pages
  // merge, see gpu::SparseImage::unbind, so this is not expected).
  std::vector<uint32_t> bind(const std::vector<uint32_t>& bricks);
  void unbind(const std::vector<uint32_t>& bricks);
  // The mappings all images' address ranges take (gpu::SparseImage::mappings).
  uint64_t mappings() const;
  // Writes bound bricks' texels, ~64 MiB at a time: each brick's texels are fetched and written
  // by one parallel task (through the mapping, or into one staging buffer), so they are written
  // while still in cache. Returns the bytes written.
  uint64_t write(const std::vector<uint32_t>& bricks, const TexelSource& texels);
  // Reads a resident brick back from its page: what the shader samples.
  std::vector<uint8_t> read_brick(uint32_t brick) const;

  uint64_t page_bytes() const { return images_[0]->page_bytes(); }
  uint64_t resident_bytes() const;
  uint64_t pool_bytes() const;  // device memory allocated for pages (chunks; >= resident bytes)

 private:
  // Where a brick's voxels go: an image, a page of it, and how many slices (0: the whole brick;
  // 1: the overlap slice that the image below a split keeps).
  struct Placement {
    uint32_t image;
    gpu::SparseImage::Page page;
    uint32_t slices;
  };
  std::vector<Placement> placements(uint32_t brick) const;
  VkExtent3D extent(uint32_t brick) const;  // clipped at the level's edge
  std::vector<uint32_t> change(const std::vector<uint32_t>& bricks, bool bind);

  gpu::Context& context_;
  VoxelType type_;
  uint32_t level_;
  BrickGrid bricks_;
  VolumeSplit split_;
  UploadPath path_;
  uint32_t channels_ = 1;
  std::vector<std::unique_ptr<gpu::SparseImage>> images_;  // along z
};

}  // namespace sparsecast
