#pragma once
// Screen-space tile culling of the ray cast (issue 31 item 3): which 8x8 workgroup tiles of an
// image hold a pixel whose ray may meet the volume's box [0, dims]. On lavapipe a ray that misses
// the box still costs ~9 ns (generateRay, the slab test, the store); RayCastPass dispatches only
// the tiles listed here and clears the others to what a missing ray stores (0, 0, 0, 0).
#include <cstdint>
#include <vector>

#include "shared_types.h"

namespace sparsecast {

struct TileCull {
  // true: every tile of the region may be hit (or the test could not decide): dispatch them all.
  bool all = true;
  // Otherwise the tiles that may be hit, each (tx | ty << 16): the region's workgroup (tx, ty),
  // i.e. pixels (tile_x + 8 tx .., tile_y + 8 ty ..) of the image.
  std::vector<uint32_t> tiles;
  uint32_t tiles_x = 0, tiles_y = 0;  // the region's workgroups along x and y
};

// The tiles of the `width` x `height` region at (params.tile_x, params.tile_y) of the
// params.image_size image that rays of these params (generateRay, shaders/raycast_common.glsl)
// may hit the box [0, params.dims] in. Conservative: a tile left out holds only pixels whose rays
// miss the box in the shader's float arithmetic (tile_cull.cpp says why).
TileCull cull_tiles(const shader::RayCastParams& params, unsigned width, unsigned height);

}  // namespace sparsecast
