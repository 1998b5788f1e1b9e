#version 460
// One separable pass of the Chebyshev (L-infinity) distance transform over the block grid, in
// the manner of Saito and Toriwaki: g(y) = min over y' of max(|y - y'|, f(y')) along one axis.
// Three passes (x, y, z) give D(b) = min over occupied o of max_j |b_j - o_j|, clamped at 255,
// because the L-infinity norm is the max of per-axis distances and min/max compose axis by axis.
// Each invocation sweeps one row forward and backward. The first (x) pass reads the binary
// occupancy map and needs only running counters; the y and z passes keep a monotone deque of
// candidates (positions with strictly increasing values, so at most 256 of them) and find the
// lower envelope of the functions max(|y - y'|, f(y')) in linear time.
#extension GL_GOOGLE_include_directive : require
#include "shared_types.h"

layout(local_size_x = kDistanceLocalSize, local_size_y = 1, local_size_z = 1) in;

layout(set = 0, binding = kBindingDistInput, r8ui) uniform readonly uimage3D inputMap;
layout(set = 0, binding = kBindingDistOutput, r8ui) uniform uimage3D outputMap;

layout(push_constant) uniform PushConstants { DistanceParams params; };

// Deque entries pack position (bits 8..31; rows are at most 4096 blocks) and value (bits 0..7)
// into one word, so that each access is one private-memory access.
uint queue[256];
uint entryPos(uint e) { return e >> 8; }
uint entryVal(uint e) { return e & 255u; }
uint cost(uint e, uint t, bool forward) {
  return max(forward ? t - entryPos(e) : entryPos(e) - t, entryVal(e));
}

ivec3 cellOf(uvec2 row, uint t) {
  const uint axis = params.pass.x;
  if (axis == 0u) return ivec3(t, row.x, row.y);
  if (axis == 1u) return ivec3(row.x, t, row.y);
  return ivec3(row.x, row.y, t);
}

// 1D distance to the nearest occupied cell of the row (the first pass, on the occupancy map:
// 0 = occupied, 1 = empty): two running counters, no deque needed for binary input.
void binarySweeps(uvec2 row, uint length) {
  uint run = kMaxDistance;
  for (uint t = 0u; t < length; ++t) {
    const ivec3 cell = cellOf(row, t);
    run = imageLoad(inputMap, cell).r == 0u ? 0u : min(run + 1u, kMaxDistance);
    imageStore(outputMap, cell, uvec4(run));
  }
  run = kMaxDistance;
  for (uint k = 0u; k < length; ++k) {
    const ivec3 cell = cellOf(row, length - 1u - k);
    run = imageLoad(inputMap, cell).r == 0u ? 0u : min(run + 1u, kMaxDistance);
    imageStore(outputMap, cell, uvec4(min(run, imageLoad(outputMap, cell).r)));
  }
}

// One sweep of the lower envelope; forward: candidates y' <= y, backward: y' >= y. The deque
// holds candidates with strictly increasing values (so at most 256); the cost of candidates
// along it is first decreasing then increasing, so the best is at the front after popping.
void envelopeSweep(uvec2 row, uint length, bool forward) {
  uint head = 0u, tail = 0u;
  for (uint k = 0u; k < length; ++k) {
    const uint t = forward ? k : length - 1u - k;
    const ivec3 cell = cellOf(row, t);
    const uint f = imageLoad(inputMap, cell).r;
    while (tail > head && cost(queue[(tail - 1u) & 255u], t, forward) >= f) --tail;
    queue[tail & 255u] = (t << 8) | f;
    ++tail;
    while (tail - head >= 2u &&
           cost(queue[head & 255u], t, forward) >= cost(queue[(head + 1u) & 255u], t, forward))
      ++head;
    uint best = min(cost(queue[head & 255u], t, forward), kMaxDistance);
    if (!forward) best = min(best, imageLoad(outputMap, cell).r);
    imageStore(outputMap, cell, uvec4(best));
  }
}

void main() {
  const uint axis = params.pass.x;
  const uvec3 dims = params.map_dims.xyz;
  const uint length = dims[axis];
  const uint rowsA = axis == 0u ? dims.y : dims.x;
  const uint rowsB = axis == 2u ? dims.y : dims.z;
  const uint rowIndex = gl_GlobalInvocationID.x;
  if (rowIndex >= rowsA * rowsB) return;
  const uvec2 row = uvec2(rowIndex % rowsA, rowIndex / rowsA);
  if (params.pass.y != 0u) {
    binarySweeps(row, length);
  } else {
    envelopeSweep(row, length, true);
    envelopeSweep(row, length, false);
  }
}
