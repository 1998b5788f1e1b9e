#version 460
// Ray caster: one invocation per pixel, front-to-back compositing, manual trilinear sampling,
// sampling per Deakin & Knackstedt Eqns 1-4, and (when specialised with skipping on) block or
// Chebyshev empty-space skipping per Eqns 5-11. src/reference/reference_raycaster.cpp is the
// scalar double-precision twin of the sampling and compositing; keep the two in step.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_image_load_formatted : require
#extension GL_KHR_shader_subgroup_basic : require  // subgroupElect: the stats variant's step counts
#include "shared_types.h"

layout(local_size_x = kRayCastLocalSizeX, local_size_y = kRayCastLocalSizeY, local_size_z = 1) in;

layout(constant_id = kSpecCountSamples) const bool kCountSamples = false;
layout(constant_id = kSpecEarlyRayTermination) const bool kEarlyRayTermination = true;
layout(constant_id = kSpecEmptySpaceSkipping) const bool kEmptySpaceSkipping = false;

layout(constant_id = kSpecVolumeImages) const uint kVolumeImages = 1;
layout(constant_id = kSpecMultiResolution) const bool kMultiResolution = false;
layout(constant_id = kSpecFilter) const uint kFilter = kFilterExact;
layout(constant_id = kSpecAnisotropic) const bool kAnisotropic = false;
layout(constant_id = kSpecCellMap) const bool kCellMap = false;
layout(constant_id = kSpecCellMargin) const float kCellMargin = 0.0;
layout(constant_id = kSpecColumnRuns) const bool kColumnRuns = false;
layout(constant_id = kSpecBlend) const uint kBlend = kBlendComposite;
layout(constant_id = kSpecChannels) const uint kChannels = 1;
layout(constant_id = kSpecPackedChannels) const bool kPackedChannels = false;
layout(constant_id = kSpecOpacityTable) const bool kOpacityTable = false;
layout(constant_id = kSpecVisibleRuns) const bool kVisibleRuns = false;
layout(constant_id = kSpecNeighbourTexels) const bool kNeighbourTexels = false;
#ifndef SPARSECAST_NO_EFFECTS
layout(constant_id = kSpecShading) const bool kShading = false;
layout(constant_id = kSpecGradientOpacity) const bool kGradientOpacity = false;
layout(constant_id = kSpecJitter) const bool kJitter = false;
layout(constant_id = kSpecTransfer2D) const bool kTransfer2D = false;
#endif

// The volume: storage images read with imageLoad (same bits as texelFetch through a sampler, 1.9x
// its speed on lavapipe). No format qualifier (shaderStorageImageReadWithoutFormat): one pipeline
// reads R8, R16 and R32F images, normalised as a sampler would.
layout(set = 0, binding = kBindingVolume) uniform readonly image3D volumeTexture;
layout(set = 0, binding = kBindingVolume1 + 0) uniform readonly image3D volumeTexture1;
layout(set = 0, binding = kBindingVolume1 + 1) uniform readonly image3D volumeTexture2;
layout(set = 0, binding = kBindingVolume1 + 2) uniform readonly image3D volumeTexture3;
layout(set = 0, binding = kBindingVolume1 + 3) uniform readonly image3D volumeTexture4;
layout(set = 0, binding = kBindingVolume1 + 4) uniform readonly image3D volumeTexture5;
layout(set = 0, binding = kBindingVolume1 + 5) uniform readonly image3D volumeTexture6;
layout(set = 0, binding = kBindingVolume1 + 6) uniform readonly image3D volumeTexture7;
// The same images through a linear sampler (kFilter == kFilterLinear only).
layout(set = 0, binding = kBindingVolumeSampled + 0) uniform sampler3D volumeSampled;
layout(set = 0, binding = kBindingVolumeSampled + 1) uniform sampler3D volumeSampled1;
layout(set = 0, binding = kBindingVolumeSampled + 2) uniform sampler3D volumeSampled2;
layout(set = 0, binding = kBindingVolumeSampled + 3) uniform sampler3D volumeSampled3;
layout(set = 0, binding = kBindingVolumeSampled + 4) uniform sampler3D volumeSampled4;
layout(set = 0, binding = kBindingVolumeSampled + 5) uniform sampler3D volumeSampled5;
layout(set = 0, binding = kBindingVolumeSampled + 6) uniform sampler3D volumeSampled6;
layout(set = 0, binding = kBindingVolumeSampled + 7) uniform sampler3D volumeSampled7;
layout(set = 0, binding = kBindingCoarseVolume) uniform readonly image3D coarseTexture;
layout(set = 0, binding = kBindingNeighbours) uniform readonly image3D neighbourTexels;
layout(set = 0, binding = kBindingLodMap, r8ui) uniform readonly uimage3D lodMap;
// The tables: a kLutSize x kMaxDrawnChannels RGBA32F storage image, row k drawn channel k's (imageLoad is faster than a storage buffer on
// lavapipe, with the same bits).
layout(set = 0, binding = kBindingLut, rgba32f) uniform readonly image2D lutImage;
layout(set = 0, binding = kBindingOutput, rgba32f) uniform writeonly image2D outputImage;
layout(std430, set = 0, binding = kBindingCounters) buffer CounterBuffer { uint counters[]; };
// The maps too are storage images (R8_UINT, in GENERAL, as the passes that build them write them).
layout(set = 0, binding = kBindingSkipMap, r8ui) uniform readonly uimage3D skipMap;
layout(set = 0, binding = kBindingOctantMap, r8ui) uniform readonly uimage3D octantMap;
layout(set = 0, binding = kBindingColumnMap, r8ui) uniform readonly uimage3D columnMap;
layout(set = 0, binding = kBindingCellMap, rgba32ui) uniform readonly uimage3D cellMap;
layout(set = 0, binding = kBindingChannelMasks, r8ui) uniform readonly uimage3D channelMasks;
layout(std430, set = 0, binding = kBindingEffects) readonly buffer EffectBuffer { EffectParams effects; };
layout(std430, set = 0, binding = kBindingLut2D) readonly buffer Lut2DBuffer { vec4 lut2d[]; };
layout(std430, set = 0, binding = kBindingChannels) readonly buffer ChannelBuffer { ChannelParams channels; };
layout(std430, set = 0, binding = kBindingTiles) readonly buffer TileBuffer { uint tileList[]; };

layout(push_constant) uniform PushConstants { RayCastParams params; };

#include "raycast_common.glsl"
#include "raycast_clip.glsl"
#include "raycast_channels.glsl"
#ifndef SPARSECAST_NO_EFFECTS
#include "raycast_effects.glsl"
#include "raycast_iso.glsl"
#endif

void addCounter(uint lowSlot, uint value) {
  // Each atomicAdd is one indivisible addition, so its own wrap-around is detected exactly.
  const uint before = atomicAdd(counters[lowSlot], value);
  if (before + value < before) atomicAdd(counters[lowSlot + 1u], 1u);
}

// One ray's march between its steps: marchStep takes one step (a map read that may skip, or one
// sample) of the loop every pixel's ray runs. The loop is `while (marching) marchStep()`, with no
// break or continue in its body (each ends a step by returning): on llvmpipe that form ran the
// same samples 0.93-1.25x as fast as one loop with continue and break in its branches (median
// about 1.06, the dense head 1.11-1.25; docs/benchmarks.md, 2026-12-25 (session 28)), likely
// because every jump out of a divergent branch keeps a mask of its own through the iteration.
struct RayMarch {
  uvec2 pixel;
  bool inImage;   // the pixel lies in the image (else nothing is traced or stored)
  bool hit;       // the ray meets the volume (inside the clip)
  bool marching;  // samples are left (seg.firstSample <= i < seg.sampleCount, no termination)
  RaySegment seg;
  vec3 stepInBlocks;  // Eqn 6: delta u_M = (d / B) delta t
  vec3 inverseStep;
  float margin;
  ivec3 octantOffset;
  vec3 columnMask;
  vec3 towardsEye;
  vec4 accumulated;
  vec4 channelMax[kMaxDrawnChannels];  // kChannels > 1, MIP: each channel's maximum (premultiplied)
  bool afterVisible;
  ivec3 sampledCell;
  uvec4 cellBits;     // kCellMap: the cell masks of block sampledCell
  uint channelBits;   // kChannels > 1: the channels whose tables have opacity in block sampledCell's range
  uint i;
  uint samplesTaken, mapSamples, skippedSamples, sampleSteps, mapSteps;
};

RayMarch startRay(uvec2 pixel) {
  RayMarch r;
  r.pixel = pixel;
  r.inImage = pixel.x < params.image_size.x && pixel.y < params.image_size.y;
  vec3 origin;
  vec3 direction;
  generateRay(pixel, origin, direction);
  r.accumulated = vec4(0.0);
  for (uint k = 0u; k < kMaxDrawnChannels; ++k) r.channelMax[k] = kBlend == kBlendMinIp && k < kChannels ? minIpStart(int(k)) : vec4(0.0);
  if (kBlend == kBlendMinIp && kChannels == 1u) r.accumulated = minIpStart(0);  // (rgb, t) until the end
  r.samplesTaken = 0u, r.mapSamples = 0u, r.skippedSamples = 0u, r.sampleSteps = 0u, r.mapSteps = 0u;
  r.hit = r.inImage && intersectVolume(origin, direction, r.seg);
  if (r.hit && (params.flags & kFlagClip) != 0u) r.hit = clipSegment(origin, direction, r.seg);
  r.towardsEye = vec3(0.0);
#ifndef SPARSECAST_NO_EFFECTS
  if (kJitter && r.hit) jitterSegment(pixel, r.seg);
  if (kShading && r.hit) r.towardsEye = -normalize(direction * effects.spacing.xyz);
#endif
  r.stepInBlocks = r.seg.step * params.inv_block_size;
  r.margin = skipMargin(params.inv_block_size);
  // Components below 1e-30 in magnitude are never used (chebyshevSkip leaves them out): their
  // reciprocal may be inf, which no later operation meets.
  r.inverseStep = 1.0 / r.stepInBlocks;
  // Anisotropic: the ray's octant picks one of the 8 maps, stacked along z: octant o's block c
  // is texel c + (0, 0, o d_M,z). The octant is the direction's signs (SkipMaps::view_octants
  // builds the octants a view's directions take): step_j has the sign of direction_j or is 0
  // (back and front are origin + s d with s_far > s_near, and rounding is monotone), and along
  // an axis the ray does not move either side of the box holds its block.
  const uint octant = (direction.x < 0.0 ? 1u : 0u) | (direction.y < 0.0 ? 2u : 0u) | (direction.z < 0.0 ? 4u : 0u);
  r.octantOffset = ivec3(0, 0, int(octant) * imageSize(skipMap).z);
  r.columnMask = vec3(equal(uvec3(0u, 1u, 2u), uvec3(params.column_axis)));
  r.afterVisible = false;
  r.sampledCell = ivec3(-1);
  r.cellBits = uvec4(0u);
  r.channelBits = 0xffu;
  r.i = r.hit ? r.seg.firstSample : 0u;
  r.marching = r.hit && r.i < r.seg.sampleCount;
  return r;
}

// One step of the ray's loop: r.marching turns false when no sample is left or none can change the pixel.
// The map is read at every block the ray enters: a block with D > 0 is skipped at once, so
// every sample taken lies (by blockOf, the same lookup the occupancy test trusts) in an
// occupied block. That matters for sparse residency: only occupied blocks' apron ranges are
// guaranteed resident, and a sample in a block marked empty for want of bricks would read a
// page that is not there. Within one occupied block the map is not read again.
// kVisibleRuns (a dense volume: every texel resident): after a visible sample the next one is
// taken without the map (on the dense head 14.7 M map reads a frame fall to 3.1 M). Should it
// lie in an empty block, it is exactly transparent and adds exactly nothing (the branches
// below), as if skipped; the next map read starts from the first transparent sample.
// Only the map decides what is skipped, so the image keeps its bits.
void marchStep(inout RayMarch r, ivec3 mapMax) {
  const uint i = r.i;
  // Eqn 4: the position comes from the index, never from an accumulated sum, so that every
  // mode that visits sample i samples exactly the same point.
  precise vec3 u = r.seg.front + float(i) * r.seg.step;
  if (kEmptySpaceSkipping && !(kVisibleRuns && r.afterVisible)) {
    const ivec3 cell = blockOf(u, params.inv_block_size, mapMax);
    if (any(notEqual(cell, r.sampledCell))) {
      const uint distance = kAnisotropic ? imageLoad(octantMap, cell + r.octantOffset).r : imageLoad(skipMap, cell).r;
      if (kCountSamples) {
        ++r.mapSamples;
        if (subgroupElect()) ++r.mapSteps;  // one lane per subgroup step counts it
      }
      if (distance > 0u) {
        const uint skip = kAnisotropic && kColumnRuns
            ? anisotropicSkip(r.seg, i, u * params.inv_block_size, r.stepInBlocks, r.inverseStep, distance,
                              imageLoad(columnMap, cell + r.octantOffset).r, r.columnMask, r.margin)
            : chebyshevSkip(r.seg, i, u * params.inv_block_size, r.stepInBlocks, r.inverseStep, distance, r.margin);
        if (kCountSamples) r.skippedSamples += skip;
        r.i = i + skip;
        r.marching = r.i < r.seg.sampleCount;
        return;
      }
      r.sampledCell = cell;
      if (kCellMap) r.cellBits = imageLoad(cellMap, cell);
      if (kChannels > 1u) r.channelBits = imageLoad(channelMasks, cell).r;
    }
  }
  r.i = i + 1u;
  r.marching = r.i < r.seg.sampleCount;
  // Multi-resolution: a block whose fine bricks are not resident samples the coarse level at
  // the same point (coarse texel = u * scale); its occupancy came from the coarse summaries.
  const bool coarse = kMultiResolution && imageLoad(lodMap, blockOf(u, params.inv_block_size, mapMax)).r != 0u;
  // Cell skipping: samples in cells whose values the table maps to zero opacity are exactly
  // transparent (they would add exactly nothing below), so they are stepped over unfetched.
  if (kCellMap && !coarse && !cellVisible(u, r.sampledCell, r.cellBits)) {
    if (kCountSamples) ++r.skippedSamples;
    return;
  }
  if (kChannels > 1u) {
    // Every drawn channel sampled at u, mapped through its table and blended
    // (raycast_channels.glsl, the formulas there); false: no later sample can change the pixel.
    if (kCountSamples) {
      r.samplesTaken += bitCount(r.channelBits & ((1u << kChannels) - 1u));
      if (subgroupElect()) ++r.sampleSteps;
    }
    precise vec4 accumulated = r.accumulated;  // as the sums below: nothing contracted
    if (!blendChannels(u, coarse, r.channelBits, r.seg.stepLength, accumulated, r.channelMax)) r.marching = false;
    r.accumulated = accumulated;
    return;
  }
  const float value = coarse ? sampleCoarse(u * params.coarse_scale, 0) : sampleVolume(u, 0);
  if (kCountSamples) {
    ++r.samplesTaken;
    if (subgroupElect()) ++r.sampleSteps;
  }
#ifndef SPARSECAST_NO_EFFECTS
  // Iso (raycast_iso.glsl): the first sample at or above the value ends the ray, whether
  // early ray termination is on or not (no later sample changes the pixel); the samples
  // below it change nothing, so the blocks that skipping steps over (all below) are as if read.
  if (kBlend == kBlendIso) {
    if (isoReached(value)) {
      r.accumulated = isoSurface(r.seg, i, coarse, mapMax, r.octantOffset, r.towardsEye);
      r.marching = false;
    }
    return;
  }
#endif
  // Below effects.table_prefix.x the table's two entries (k and k + 1 <= n - 1, of the first n,
  // which have opacity exactly 0) give opacity mix(0, 0, f) = 0 exactly: the sample is exactly
  // transparent without reading the table. Every use of rgba below is gated on an opacity
  // above 0 (or above the accumulated one, >= 0), so its colour, here 0, is never read. One
  // position (one value, finite: non-finite voxels are replaced on load, core/volume.cpp)
  // decides both, and the table's own reads, when taken, are the same as before. Most samples in occupied blocks are transparent ones (96 % of the king snake's), and
  // on llvmpipe the table's two image reads are skipped where no lane of the SIMD vector takes
  // them: 0.94-1.26x as fast, median 1.11 (exact correction, 512^2, the seven bench_peers cases;
  // docs/benchmarks.md, 2026-12-25 (session 29)), the same bits.
  const float position = tablePosition(value);
  vec4 rgba = vec4(0.0);
  if (position >= effects.table_prefix.x) rgba = lookupTableAt(position, 0);
  if (kVisibleRuns) r.afterVisible = rgba.a > 0.0;
#ifndef SPARSECAST_NO_EFFECTS
  // Effects change only samples that the value's transfer function makes visible, so the
  // occupancy map (from values alone) stays conservative and skipping stays exact. The
  // gradient is computed only here, and only in variants that ask for it.
  if ((kShading || kGradientOpacity || kTransfer2D) && rgba.a > 0.0) {
    const vec3 gradient = gradientAt(u, coarse);
    // The 1D table (the 2D function's maximum over its rows, see transfer_2d in effects.hpp)
    // decided visibility; the 2D table gives the sample's colour and opacity.
    if (kTransfer2D) rgba = lookupTransfer2D(value, gradientLength(gradient) * effects.gradient_map.y);
    if (kGradientOpacity) rgba.a *= gradientOpacity(gradientLength(gradient));
    if (kShading) rgba.rgb = shade(rgba.rgb, gradient, r.towardsEye);
  }
#endif
  // Exactly transparent samples contribute exactly nothing; the branch makes that a fact of
  // the code rather than of pow() rounding, which empty-space skipping relies on (in every
  // blend mode: BlendMode in core/render_settings.hpp; the oracle's trace() is the twin).
  // `precise`: no operation on the sums is contracted (fused) or reordered, as in the oracle.
  precise vec4 accumulated = r.accumulated;
  if (kBlend == kBlendMinIp) {
    const vec4 t = lookupTransparency(value, 0);
    if (t.a > accumulated.a) {  // strictly more transparent: the first of equal minima stays
      accumulated = t;
      if (kEarlyRayTermination && t.a >= 1.0) r.marching = false;  // no later sample is less opaque
    }
  } else if (kBlend == kBlendMip) {
    if (rgba.a > accumulated.a) {  // strictly larger: the first of equal maxima stays
      accumulated = vec4(rgba.rgb * rgba.a, rgba.a);
      if (kEarlyRayTermination && rgba.a >= 1.0) r.marching = false;  // no later sample is larger
    }
  } else if (kBlend == kBlendAverage) {
    if (rgba.a > 0.0) accumulated += vec4(rgba.rgb * rgba.a, rgba.a);
  } else if (kBlend == kBlendAdditive) {
    if (rgba.a > 0.0) {
      accumulated += vec4(rgba.rgb * rgba.a, rgba.a) * r.seg.stepLength;
      // The sums only grow and are clamped to 1 at the end: once all four reach 1 the
      // result is fixed.
      if (kEarlyRayTermination && all(greaterThanEqual(accumulated, vec4(1.0)))) r.marching = false;
    }
  } else if (rgba.a > 0.0) {
    // kOpacityTable: the entries were corrected for the view's nominal step on the host.
    const float alpha = kOpacityTable ? rgba.a : correctOpacity(rgba.a, r.seg.stepLength);
    precise float weight = (1.0 - accumulated.a) * alpha;
    accumulated.rgb += weight * rgba.rgb;
    accumulated.a += weight;
    if (kEarlyRayTermination && accumulated.a >= params.ert_threshold) r.marching = false;
  }
  r.accumulated = accumulated;
}

// The pixel from the march's sums, stored in the tile; the stats variant's counts added.
void finishRay(RayMarch r, uvec2 tile) {
  if (!r.inImage) return;
  vec4 accumulated = r.accumulated;
  // A ray that misses the volume is black in MinIp too (its start is not a sample).
  if (kChannels > 1u && (kBlend == kBlendMip || kBlend == kBlendMinIp)) accumulated = r.hit ? sumChannelMaxima(r.channelMax) : vec4(0.0);
  else if (kBlend == kBlendMinIp) accumulated = r.hit ? minIpPixel(accumulated) : vec4(0.0);
  // Average: over the n samples of Eqn 2 inside the clip (seg.firstSample .. seg.sampleCount - 1,
  // taken or skipped alike); no ray, black.
  if (kBlend == kBlendAverage && r.hit && r.seg.sampleCount > r.seg.firstSample)
    accumulated = accumulated / float(r.seg.sampleCount - r.seg.firstSample);
  // With several channels the sum of theirs is clamped too (the fluorescence convention); one
  // channel's average is at most 1 already (n values of at most 1 sum to at most n, rounding
  // being monotone), and its code stays as it was.
  if (kBlend == kBlendAdditive || (kChannels > 1u && kBlend == kBlendAverage)) accumulated = min(accumulated, vec4(1.0));
  imageStore(outputImage, ivec2(r.pixel - tile), accumulated);
  if (kCountSamples) {
    addCounter(kCounterVolumeSamplesLow, r.samplesTaken);
    addCounter(kCounterMapSamplesLow, r.mapSamples);
    addCounter(kCounterSkippedLow, r.skippedSamples);
    addCounter(kCounterSampleStepsLow, r.sampleSteps);
    addCounter(kCounterMapStepsLow, r.mapSteps);
    atomicAdd(counters[kCounterRays], 1u);
  }
}

// The pixel of Morton index m in the workgroup's 8x8 tile.
uvec2 mortonPixel(uvec2 tile, uvec2 group, uint m) {
  const uvec2 local = uvec2((m & 1u) | ((m >> 1u) & 2u) | ((m >> 2u) & 4u),
                            ((m >> 1u) & 1u) | ((m >> 2u) & 2u) | ((m >> 3u) & 4u));
  return tile + group * uvec2(kRayCastLocalSizeX, kRayCastLocalSizeY) + local;
}

void main() {
  // The 64 invocations of an 8x8 workgroup cover its 8x8 pixels in Morton order, so that the 8
  // lanes of a SIMD vector on llvmpipe (consecutive invocation indices) trace a 4x2 tile rather
  // than a row of 8: neighbouring rays skip and sample more alike.
  const uint li = gl_LocalInvocationIndex;
  // A tile's workgroups start at its origin (a multiple of 8): each pixel is traced exactly as in
  // the untiled image (rays and jitter from the image's own coordinates), and stored at its place
  // in the tile.
  // Tile culling (kFlagTileList): workgroup k of the list's dispatch traces the listed workgroup
  // of the 2-D grid, the same pixels with the same invocations as there (padding: past the image).
  uvec2 group = gl_WorkGroupID.xy;
  if ((params.flags & kFlagTileList) != 0u) {
    const uint listed = tileList[gl_WorkGroupID.y * kTileListRow + gl_WorkGroupID.x];
    group = uvec2(listed & 0xffffu, listed >> 16u);
  }
  const uvec2 tile = uvec2(params.tile_x, params.tile_y);
  if (kFilter == kFilterLinear && kVolumeImages == 1u) gInverseVolumeSize = 1.0 / vec3(textureSize(volumeSampled, 0));
  const ivec3 mapMax = imageSize(skipMap) - 1;
  RayMarch ray = startRay(mortonPixel(tile, group, li));
  while (ray.marching) marchStep(ray, mapMax);
  finishRay(ray, tile);
}
