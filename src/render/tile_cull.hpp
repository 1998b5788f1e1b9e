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

// Every tile of a tiles_x x tiles_y region, row by row (the list of a frame that culls nothing).
std::vector<uint32_t> all_tiles(uint32_t tiles_x, uint32_t tiles_y);

// Reorders a list of tiles (in row order) for a device whose compute threads each take one
// contiguous run of a dispatch's workgroups: lavapipe's thread pool (llvmpipe's lp_cs_tpool)
// gives each of its T threads the next n / T workgroups in one piece (and the n mod T left over
// one at a time). A list in row order so puts the image's top rows on one thread and its bottom
// rows on another, and the frame waits for the half with more of the volume in it: at 512^2 on
// a 2-CPU VM the marmoset view kept the two threads 71-74 % busy together (97 % dealt). Dealt,
// the tiles of tile row ty go to run ty mod T (in their order): each thread takes every T-th
// row, so a like share of every part of the image, and still walks each row's neighbouring
// tiles in order. Rows measured about as fast as bands of 2 or 4 rows and, on most cases,
// faster than dealing single tiles (which splits each row's neighbours between threads) or
// squares of 8x8 tiles (docs/benchmarks.md, 2026-12-25 (session 29)). A permutation, so the
// images keep their bits: each pixel is traced by the same invocation of its workgroup wherever
// the workgroup stands in the list. The rows' listed tiles may differ in number, so a thread's
// run may end a row early or late.
void deal_tiles(std::vector<uint32_t>& tiles, unsigned threads);

}  // namespace sparsecast
