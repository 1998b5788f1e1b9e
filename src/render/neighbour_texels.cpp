#include "render/neighbour_texels.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>

#include "render/gpu_passes.hpp"
#include "render/resident_level.hpp"

namespace sparsecast {

bool NeighbourTexels::possible(const gpu::Context& context, const VolumeInfo& info) {
  if (bytes(info) > kMaxBytes) return false;
  VkFormatProperties props{};
  vkGetPhysicalDeviceFormatProperties(context.physical_device(), packed_image_format(info.type, 4), &props);
  return (props.optimalTilingFeatures & VK_FORMAT_FEATURE_STORAGE_IMAGE_BIT) != 0;
}

void pack_neighbour_texels(const VolumeInfo& info, const uint8_t* voxels, uint32_t z0, uint32_t count, uint8_t* dst) {
  const size_t nx = info.dims[0], ny = info.dims[1], size = voxel_size(info.type);
  const bool bias = info.type == VoxelType::Int16;  // R16_UNORM holds value + 32768 (texel_value)
  tbb::parallel_for(size_t(0), size_t(count) * ny, [&](size_t row) {
    const size_t z = z0 + row / ny, y = row % ny, y1 = std::min(y + 1, ny - 1);
    const uint8_t* lower = voxels + (z * ny + y) * nx * size;  // row y of slice z
    const uint8_t* upper = voxels + (z * ny + y1) * nx * size;
    uint8_t* out = dst + row * nx * 4 * size;
    for (size_t x = 0; x < nx; ++x) {
      const size_t x1 = std::min(x + 1, nx - 1);
      uint8_t* texel = out + x * 4 * size;
      std::memcpy(texel, lower + x * size, size);
      std::memcpy(texel + size, lower + x1 * size, size);
      std::memcpy(texel + 2 * size, upper + x * size, size);
      std::memcpy(texel + 3 * size, upper + x1 * size, size);
      if (bias)
        for (size_t c = 0; c < 4; ++c) texel[c * size + 1] ^= 0x80;
    }
  });
}

NeighbourTexels::NeighbourTexels(gpu::Context& context, const DenseVolume& volume) {
  const VolumeInfo& info = volume.info;
  image_ = std::make_unique<gpu::Image>(context, VK_IMAGE_TYPE_3D, packed_image_format(info.type, 4),
                                        VkExtent3D{info.dims[0], info.dims[1], info.dims[2]},
                                        render_detail::kVolumeImageUsage);
  render_detail::upload_3d(context, *image_, 4 * voxel_size(info.type), [&](uint32_t z0, uint32_t slices, void* dst) {
    pack_neighbour_texels(info, volume.data.data(), z0, slices, static_cast<uint8_t*>(dst));
  }, render_detail::kVolumeImageLayout);
}

}  // namespace sparsecast
