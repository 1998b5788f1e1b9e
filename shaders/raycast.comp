#version 460
// Ray caster: one invocation per pixel, front-to-back compositing, manual trilinear sampling,
// sampling per Deakin & Knackstedt Eqns 1-4. src/reference/reference_raycaster.cpp is the scalar
// double-precision twin of this file; keep the two in step.
#extension GL_GOOGLE_include_directive : require
#include "shared_types.h"

layout(local_size_x = kRayCastLocalSizeX, local_size_y = kRayCastLocalSizeY, local_size_z = 1) in;

layout(constant_id = kSpecCountSamples) const bool kCountSamples = false;
layout(constant_id = kSpecEarlyRayTermination) const bool kEarlyRayTermination = true;

layout(set = 0, binding = kBindingVolume) uniform sampler3D volumeTexture;
layout(std430, set = 0, binding = kBindingLut) readonly buffer LutBuffer { vec4 lut[]; };
layout(set = 0, binding = kBindingOutput, rgba32f) uniform writeonly image2D outputImage;
layout(std430, set = 0, binding = kBindingCounters) buffer CounterBuffer { uint counters[]; };

layout(push_constant) uniform PushConstants { RayCastParams params; };

#include "raycast_common.glsl"

void main() {
  const uvec2 pixel = gl_GlobalInvocationID.xy;
  if (pixel.x >= params.image_size.x || pixel.y >= params.image_size.y) return;

  vec3 origin;
  vec3 direction;
  generateRay(pixel, origin, direction);

  vec4 accumulated = vec4(0.0);
  uint samplesTaken = 0u;
  RaySegment seg;
  if (intersectVolume(origin, direction, seg)) {
    for (uint i = 0u; i < seg.sampleCount; ++i) {
      // Eqn 4: the position comes from the index, never from an accumulated sum, so that every
      // mode that visits sample i (with or without skipping) samples exactly the same point.
      const vec3 u = seg.front + float(i) * seg.step;
      const float value = sampleVolume(u);
      if (kCountSamples) ++samplesTaken;
      const vec4 rgba = lookupTransferFunction(value);
      // Exactly transparent samples contribute exactly nothing; the branch makes that a fact of
      // the code rather than of pow() rounding, which empty-space skipping relies on.
      if (rgba.a > 0.0) {
        const float alpha = correctOpacity(rgba.a, seg.stepLength);
        const float weight = (1.0 - accumulated.a) * alpha;
        accumulated.rgb += weight * rgba.rgb;
        accumulated.a += weight;
        if (kEarlyRayTermination && accumulated.a >= params.value_map.w) break;
      }
    }
  }
  imageStore(outputImage, ivec2(pixel), accumulated);
  if (kCountSamples) {
    // Each atomicAdd is one indivisible addition, so its own wrap-around is detected exactly.
    const uint before = atomicAdd(counters[kCounterVolumeSamplesLow], samplesTaken);
    if (before + samplesTaken < before) atomicAdd(counters[kCounterVolumeSamplesHigh], 1u);
    atomicAdd(counters[kCounterRays], 1u);
  }
}
