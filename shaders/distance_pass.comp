#version 460
// One separable pass of the Chebyshev (L-infinity) distance transform over the block grid, in
// the manner of Saito and Toriwaki: g(y) = min over y' of max(|y - y'|, f(y')) along one axis.
// Three passes (x, y, z) give D(b) = min over occupied o of max_j |b_j - o_j|, clamped at 255,
// because the L-infinity norm is the max of per-axis distances and min/max compose axis by axis.
// Each invocation sweeps one row forward and backward with a monotone deque of candidates
// (positions with strictly increasing values, so at most 256 of them): the lower envelope of
// the functions max(|y - y'|, f(y')) is found in linear time.
#extension GL_GOOGLE_include_directive : require
#include "shared_types.h"

layout(local_size_x = kDistanceLocalSize, local_size_y = 1, local_size_z = 1) in;

layout(set = 0, binding = kBindingDistInput, r8ui) uniform readonly uimage3D inputMap;
layout(set = 0, binding = kBindingDistOutput, r8ui) uniform uimage3D outputMap;

layout(push_constant) uniform PushConstants { DistanceParams params; };

uint queuePos[256];
uint queueVal[256];

ivec3 cellOf(uvec2 row, uint t) {
  const uint axis = params.pass.x;
  if (axis == 0u) return ivec3(t, row.x, row.y);
  if (axis == 1u) return ivec3(row.x, t, row.y);
  return ivec3(row.x, row.y, t);
}

uint inputValue(ivec3 cell) {
  const uint v = imageLoad(inputMap, cell).r;
  if (params.pass.y != 0u) return v == 0u ? 0u : kMaxDistance;  // occupancy: 0 = occupied
  return v;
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

  // Forward sweep: candidates y' <= y.
  uint head = 0u, tail = 0u;
  for (uint t = 0u; t < length; ++t) {
    const uint f = inputValue(cellOf(row, t));
    while (tail > head && max(t - queuePos[(tail - 1u) & 255u], queueVal[(tail - 1u) & 255u]) >= f)
      --tail;
    queuePos[tail & 255u] = t;
    queueVal[tail & 255u] = f;
    ++tail;
    while (tail - head >= 2u &&
           max(t - queuePos[head & 255u], queueVal[head & 255u]) >=
               max(t - queuePos[(head + 1u) & 255u], queueVal[(head + 1u) & 255u]))
      ++head;
    const uint best = max(t - queuePos[head & 255u], queueVal[head & 255u]);
    imageStore(outputMap, cellOf(row, t), uvec4(min(best, kMaxDistance)));
  }
  // Backward sweep: candidates y' >= y; the result is the smaller of both sweeps.
  head = 0u;
  tail = 0u;
  for (uint k = 0u; k < length; ++k) {
    const uint t = length - 1u - k;
    const uint f = inputValue(cellOf(row, t));
    while (tail > head && max(queuePos[(tail - 1u) & 255u] - t, queueVal[(tail - 1u) & 255u]) >= f)
      --tail;
    queuePos[tail & 255u] = t;
    queueVal[tail & 255u] = f;
    ++tail;
    while (tail - head >= 2u &&
           max(queuePos[head & 255u] - t, queueVal[head & 255u]) >=
               max(queuePos[(head + 1u) & 255u] - t, queueVal[(head + 1u) & 255u]))
      ++head;
    const uint best = max(queuePos[head & 255u] - t, queueVal[head & 255u]);
    const ivec3 cell = cellOf(row, t);
    const uint forward = imageLoad(outputMap, cell).r;
    imageStore(outputMap, cell, uvec4(min(min(best, forward), kMaxDistance)));
  }
}
