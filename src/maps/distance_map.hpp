#pragma once
// Skip maps built on the host (with occupancy_map of block_grid.hpp): the Chebyshev distance map
// and the octant maps from the occupancy map, exact twins of shaders/occupancy.comp and shaders/distance_pass.comp.
// On a CPU device (lavapipe) the "GPU" is these same cores, and native code that walks the grid
// in memory order beats the per-row deque of the GPU passes by an order of magnitude; the
// renderer builds its maps here there and copies them into the images (SkipMaps).
#include <cstdint>
#include <vector>

#include "core/volume.hpp"

namespace sparsecast {

// Chebyshev (L-infinity) distance in blocks to the nearest occupied block (occupancy 0),
// clamped at 255 (kMaxDistance); 255 everywhere when no block is occupied. Equal to
// chebyshev_distance_brute_force. Two raster sweeps with the 3x3x3 half masks (see the .cpp).
std::vector<uint8_t> chebyshev_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map);
// The same into `out` (resized; a kept buffer saves the page faults of a fresh one per build).
void chebyshev_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map, std::vector<uint8_t>& out);

// Anisotropic maps (Deakin and Knackstedt's 2020 follow-up, per octant): for each of the 8 ray
// octants o (bit j of o set: the ray goes towards -j), the Chebyshev distance to the nearest
// occupied block in that octant of each block (its own block and those ahead of it along every
// axis), clamped at 255. A ray going into octant o skips the box of D_o blocks ahead of it.
// `out` holds the 8 maps one after the other: block i's octant o at o n + i (n blocks), which is
// the layout of one grid 8 times as deep (octant o in planes o d_z .. (o + 1) d_z - 1).
void octant_distance_maps(const std::vector<uint8_t>& occupancy, const Dims& map, std::vector<uint8_t>& out);
// Octant o's map alone, into out[0 .. n) (the renderer builds only the octants a view's rays use).
void octant_distance_map(const std::vector<uint8_t>& occupancy, const Dims& map, int octant, uint8_t* out);

// Column runs along one axis in octant o's direction (bit `axis` of o set: towards -axis): the
// number of empty blocks from each block on along that axis, itself included, before the first
// occupied block or the grid's edge, clamped at 255; 0 on occupied blocks. With the octant map's
// D they give two empty boxes ahead of a ray in octant o: D x D x D, and 1 x 1 x R along the
// axis (a ray near that axis crosses far more than D blocks of an empty column beside a
// surface, where D stays small). Into out[0 .. n).
void octant_column_runs(const std::vector<uint8_t>& occupancy, const Dims& map, int octant, int axis, uint8_t* out);

}  // namespace sparsecast
