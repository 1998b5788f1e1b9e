#version 460
// Occupancy map for the current transfer function, one invocation per block. A block is
// occupied when any sample whose trilinear footprint lies in the block plus its one-voxel apron
// can be non-transparent: the table entries that interpolation between the block's (apron) min
// and max can touch, widened by one entry each side against rounding, contain a non-zero alpha.
// The prefix sum of (alpha > 0) over the table answers that in O(1), so a transfer-function
// change costs this one pass.
#extension GL_GOOGLE_include_directive : require
#include "shared_types.h"

layout(local_size_x = kOccupancyLocalSize, local_size_y = kOccupancyLocalSize,
       local_size_z = kOccupancyLocalSize) in;

layout(set = 0, binding = kBindingOccMinMax) uniform usampler3D blockMinMax;
layout(std430, set = 0, binding = kBindingOccPrefix) readonly buffer PrefixBuffer { uint prefix[]; };
layout(set = 0, binding = kBindingOccOutput, r8ui) uniform writeonly uimage3D occupancy;

layout(push_constant) uniform PushConstants { OccupancyParams params; };

void main() {
  const uvec3 block = gl_GlobalInvocationID;
  if (any(greaterThanEqual(block, params.map_dims.xyz))) return;
  const uint packed = texelFetch(blockMinMax, ivec3(block), 0).r;
  const uint qMin = packed & 0xffffu, qMax = packed >> 16;
  // Table position of a quantised value: q / levels * (N - 1). The shader's lookup touches
  // entries floor(x) and floor(x) + 1; one more entry on each side absorbs float rounding.
  const float toTable = float(kLutSize - 1u) / float(kBlockValueLevels);
  const int lo = max(int(floor(float(qMin) * toTable)) - 1, 0);
  const int hi = min(int(floor(float(qMax) * toTable)) + 2, int(kLutSize) - 1);
  // min > max: kBlockNotResident (a brick its apron touches is not bound): empty.
  const bool occupied = qMin <= qMax && prefix[hi + 1] - prefix[lo] > 0u;
  imageStore(occupancy, ivec3(block), uvec4(occupied ? 0u : 1u));
}
