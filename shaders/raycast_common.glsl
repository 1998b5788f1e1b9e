// Shared pieces of the ray-cast shaders. Expects `params` (RayCastParams), `volumeTexture` and `lut`.

struct RaySegment {
  vec3 front;        // first sample position, texel space
  vec3 step;         // Eqn 3 in texel units: (u_back - u_front) / (n - 1)
  uint sampleCount;  // n of Eqn 2
  float stepLength;  // length of one step in voxels, for the opacity correction
  // Clipping (raycast_clip.glsl): the samples taken are firstSample .. sampleCount - 1, still at
  // front + i step (Eqn 4 with the global index i). Without a clip firstSample is 0.
  uint firstSample;
  float sFront, sBack;  // the ray parameters of front and back (origin + s direction)
};

// Float -> integer for the indices of the loop (blocks, texels, table entries, step counts)
// without GLSL's int()/uint(): on lavapipe (Mesa 25, LLVM 15) those become saturating
// conversions (fptosi.sat) that LLVM splits into one scalar conversion per lane, with two
// compares and two moves each; perf on the marmoset frame put 16 % of it there. Here floor(x)
// (one vector rounding) is an integer-valued float in [0, 2^22]; adding 2^23 is exact (the
// float's unit in [2^23, 2^24) is 1), so the sum's bit pattern less that of 2^23 is floor(x) as
// an integer. For 0 <= x < 2^22 this is int(x) exactly (truncation and floor agree there); a
// negative x (a rounding error below 0) gives 0 as int() did, and the clamp keeps every x the
// loop can meet (coordinates near 4096, counts far below 2^22) in range.
ivec3 floorIndex(vec3 x) {
  return floatBitsToInt(floor(clamp(x, vec3(0.0), vec3(4194304.0))) + 8388608.0) - 0x4B000000;
}
uint floorIndex(float x) {
  return floatBitsToUint(floor(clamp(x, 0.0, 4194304.0)) + 8388608.0) - 0x4B000000u;
}

// Pixel centre -> ray in texel space. Row 0 is the top of the image.
void generateRay(uvec2 pixel, out vec3 origin, out vec3 direction) {
  const vec2 size = vec2(params.image_size);
  const vec2 ndc = vec2(2.0 * (float(pixel.x) + 0.5) / size.x - 1.0,
                        1.0 - 2.0 * (float(pixel.y) + 0.5) / size.y);
  if ((params.flags & kFlagOrthographic) != 0u) {
    origin = params.eye + ndc.x * params.right + ndc.y * params.up;
    direction = params.forward;
  } else {
    origin = params.eye;
    direction = params.forward + ndc.x * params.right + ndc.y * params.up;
  }
  direction = normalize(direction);
}

// Slab test against the box [0, d]. Why it is safe:
// - Rays parallel to an axis: a direction component of +0, -0 or below 1e-20 in magnitude (which
//   covers denormals, whether or not the device flushes them) takes the explicit branch: the ray
//   is inside that slab for all s or for none. 1/0 is never formed, so no inf * 0 = NaN can reach
//   the min/max below or the integer conversion of n.
// - The direction is unit length, so s is a distance in texels and stays below ~1e5 for any
//   volume up to 4096^3 seen from a sane distance.
// - Grazing an edge or a corner gives far == near: zero length, zero samples.
// - A camera inside the volume starts at s = 0.
bool intersectVolume(vec3 origin, vec3 direction, out RaySegment seg) {
  float sNear = 0.0;
  float sFar = 3.0e38;
  for (int j = 0; j < 3; ++j) {
    if (abs(direction[j]) < 1.0e-20) {
      if (origin[j] < 0.0 || origin[j] > params.dims[j]) return false;
    } else {
      const float inv = 1.0 / direction[j];
      const float s0 = (0.0 - origin[j]) * inv;
      const float s1 = (params.dims[j] - origin[j]) * inv;
      sNear = max(sNear, min(s0, s1));
      sFar = min(sFar, max(s0, s1));
    }
  }
  if (!(sFar > sNear)) return false;
  seg.firstSample = 0u;
  seg.sFront = sNear;
  seg.sBack = sFar;
  seg.front = origin + sNear * direction;
  const vec3 back = origin + sFar * direction;
  const vec3 span = back - seg.front;
  // Eqn 2: n = ceil(max(d) * |t_back - t_front| * f), with t = u / d (Eqn 1).
  const float steps = params.max_dim * length(span / params.dims) * params.sampling;
  seg.sampleCount = steps > 0.0 ? uint(ceil(steps)) : 0u;
  if (seg.sampleCount >= 2u) {
    seg.step = span / float(seg.sampleCount - 1u);  // Eqn 3
    seg.stepLength = length(seg.step);
  } else {
    // n = 1: Eqn 3 would divide by zero. One sample at the front stands for the whole (short)
    // segment; its opacity is corrected for the segment's length, which may be tiny.
    seg.step = vec3(0.0);
    seg.stepLength = length(span);
  }
  return seg.sampleCount > 0u;
}

// Texel p (image-local) of volume image `image`. With one image (kVolumeImages = 1, the
// specialisation of every unsplit volume) this is one imageLoad: the split costs nothing there.
float fetchTexel(uint image, ivec3 p) {
  if (kVolumeImages == 1u || image == 0u) return imageLoad(volumeTexture, p).r;
  switch (image) {
    case 1u: return imageLoad(volumeTexture1, p).r;
    case 2u: return imageLoad(volumeTexture2, p).r;
    case 3u: return imageLoad(volumeTexture3, p).r;
    case 4u: return imageLoad(volumeTexture4, p).r;
    case 5u: return imageLoad(volumeTexture5, p).r;
    case 6u: return imageLoad(volumeTexture6, p).r;
    default: return imageLoad(volumeTexture7, p).r;
  }
}

// The seven lerps of trilinear interpolation (x, then y, then z), shared by the fine and the
// coarse sampling so that both round identically. `precise`: see sampleVolume.
float trilinearMix(float c000, float c100, float c010, float c110, float c001, float c101, float c011, float c111,
                   vec3 f) {
  precise float c00 = mix(c000, c100, f.x);
  precise float c10 = mix(c010, c110, f.x);
  precise float c01 = mix(c001, c101, f.x);
  precise float c11 = mix(c011, c111, f.x);
  precise float c0 = mix(c00, c10, f.y);
  precise float c1 = mix(c01, c11, f.y);
  precise float value = mix(c0, c1, f.z);
  return value;
}

// 1 / the size of the (single) volume image, set once per invocation (kFilter == kFilterLinear).
vec3 gInverseVolumeSize;

// The linear filter: one filtered read of image `image` at image-local texel position u (the
// sampler clamps to the edge, as sampleVolume's clamp does). Normalised coordinates u / size:
// a sampler with unnormalised coordinates cannot read 3D images.
float filteredTexel(uint image, vec3 u) {
  if (kVolumeImages == 1u) return textureLod(volumeSampled, u * gInverseVolumeSize, 0.0).r;
  if (image == 0u) return textureLod(volumeSampled, u / vec3(textureSize(volumeSampled, 0)), 0.0).r;
  switch (image) {
    case 1u: return textureLod(volumeSampled1, u / vec3(textureSize(volumeSampled1, 0)), 0.0).r;
    case 2u: return textureLod(volumeSampled2, u / vec3(textureSize(volumeSampled2, 0)), 0.0).r;
    case 3u: return textureLod(volumeSampled3, u / vec3(textureSize(volumeSampled3, 0)), 0.0).r;
    case 4u: return textureLod(volumeSampled4, u / vec3(textureSize(volumeSampled4, 0)), 0.0).r;
    case 5u: return textureLod(volumeSampled5, u / vec3(textureSize(volumeSampled5, 0)), 0.0).r;
    case 6u: return textureLod(volumeSampled6, u / vec3(textureSize(volumeSampled6, 0)), 0.0).r;
    default: return textureLod(volumeSampled7, u / vec3(textureSize(volumeSampled7, 0)), 0.0).r;
  }
}

// Trilinear interpolation with clamp-to-edge, done by hand from eight texel fetches so that the
// result has float precision on every device (hardware filtering may use 8-bit weights) and
// matches the CPU oracle. Clamping u - 0.5 to [0, d - 1] keeps every fetch inside the image, also
// for u a rounding error outside [0, d] and for dimensions of 1.
// sliceOffset: the first slice of the channel sampled (channels stacked along z, ChannelParams);
// the clamp keeps the footprint inside that channel's own slices, so channels never bleed.
float sampleVolume(vec3 u, int sliceOffset) {
  const vec3 dimsMinusOne = params.dims - 1.0;
  if (kFilter == kFilterLinear) {
    // Clamp to the volume's edge here, as the exact path does (u - 0.5 in [0, d - 1]), rather
    // than leave it to the sampler's clamp-to-edge (the same rule while an image has the
    // volume's extent, which each image of a split volume does not along z). The image that
    // holds the footprint's lower slice holds the upper one too (see below); its slices start
    // at image * S.
    vec3 c = clamp(u, vec3(0.5), params.dims - 0.5);
    c.z += float(sliceOffset);  // exact: integers below 2^24
    if (kVolumeImages == 1u) return filteredTexel(0u, c);
    const uint image = min(floorIndex(c.z - 0.5) / params.slab_depth, kVolumeImages - 1u);
    return filteredTexel(image, c - vec3(0.0, 0.0, float(image * params.slab_depth)));
  }
  const vec3 x = clamp(u - 0.5, vec3(0.0), dimsMinusOne);
  const vec3 base = floor(x);
  const vec3 f = x - base;
  ivec3 i0 = floorIndex(base);
  ivec3 i1 = min(i0 + 1, ivec3(dimsMinusOne));
  if (kNeighbourTexels && kVolumeImages == 1u && kChannels == 1u) {
    // A dense volume of one channel, one image (sliceOffset 0; never multi-resolution, so
    // sampleCoarse has no such path): texel (x, y, z) of the copy holds the volume's
    // (x, y), (i1.x, y), (x, i1.y), (i1.x, i1.y) of slice z, with i1 = min(i0 + 1, d - 1) as here,
    // converted from the same format as the volume's own fetches: the eight values below, in the
    // same formula.
    precise vec4 lower = imageLoad(neighbourTexels, i0);
    precise vec4 upper = imageLoad(neighbourTexels, ivec3(i0.x, i0.y, i1.z));
    return trilinearMix(lower.x, lower.y, lower.z, lower.w, upper.x, upper.y, upper.z, upper.w, f);
  }
  i0.z += sliceOffset;
  i1.z += sliceOffset;
  // Split volume: the image holding slice i0.z also holds i0.z + 1 (images overlap by one
  // slice), so all eight fetches come from one image. i0.z <= d - 1 < count * S keeps the image
  // index in range; the min() only guards against a wrong S.
  uint image = 0u;
  if (kVolumeImages > 1u) {
    image = min(uint(i0.z) / params.slab_depth, kVolumeImages - 1u);
    const int zBase = int(image * params.slab_depth);
    i0.z -= zBase;
    i1.z -= zBase;
  }
  // `precise` (here and in the compositing) forbids the compiler to fuse or reorder these
  // operations; otherwise shader variants (with and without skipping) may round differently
  // and the bit-identical promise would depend on the optimiser's mood.
  precise float c000 = fetchTexel(image, ivec3(i0.x, i0.y, i0.z));
  precise float c100 = fetchTexel(image, ivec3(i1.x, i0.y, i0.z));
  precise float c010 = fetchTexel(image, ivec3(i0.x, i1.y, i0.z));
  precise float c110 = fetchTexel(image, ivec3(i1.x, i1.y, i0.z));
  precise float c001 = fetchTexel(image, ivec3(i0.x, i0.y, i1.z));
  precise float c101 = fetchTexel(image, ivec3(i1.x, i0.y, i1.z));
  precise float c011 = fetchTexel(image, ivec3(i0.x, i1.y, i1.z));
  precise float c111 = fetchTexel(image, ivec3(i1.x, i1.y, i1.z));
  return trilinearMix(c000, c100, c010, c110, c001, c101, c011, c111, f);
}

// The same trilinear interpolation on the coarse level (multi-resolution; one image).
float sampleCoarse(vec3 u, int sliceOffset) {
  const vec3 dimsMinusOne = params.coarse_dims - 1.0;
  const vec3 x = clamp(u - 0.5, vec3(0.0), dimsMinusOne);
  const vec3 base = floor(x);
  const vec3 f = x - base;
  ivec3 i0 = floorIndex(base);
  ivec3 i1 = min(i0 + 1, ivec3(dimsMinusOne));
  i0.z += sliceOffset;
  i1.z += sliceOffset;
  precise float c000 = imageLoad(coarseTexture, ivec3(i0.x, i0.y, i0.z)).r;
  precise float c100 = imageLoad(coarseTexture, ivec3(i1.x, i0.y, i0.z)).r;
  precise float c010 = imageLoad(coarseTexture, ivec3(i0.x, i1.y, i0.z)).r;
  precise float c110 = imageLoad(coarseTexture, ivec3(i1.x, i1.y, i0.z)).r;
  precise float c001 = imageLoad(coarseTexture, ivec3(i0.x, i0.y, i1.z)).r;
  precise float c101 = imageLoad(coarseTexture, ivec3(i1.x, i0.y, i1.z)).r;
  precise float c011 = imageLoad(coarseTexture, ivec3(i0.x, i1.y, i1.z)).r;
  precise float c111 = imageLoad(coarseTexture, ivec3(i1.x, i1.y, i1.z)).r;
  return trilinearMix(c000, c100, c010, c110, c001, c101, c011, c111, f);
}

// Channels packed as the components of one texel (kPackedChannels: one image, a volume in memory):
// every channel's trilinear sample from one set of eight fetches. Each component goes through the
// same clamp, weights and `precise` lerps as sampleVolume's exact path (GLSL's mix on vectors is
// componentwise), so channel k's value has the bits that sampling it alone from stacked slices gives.
vec4 sampleVolumePacked(vec3 u) {
  const vec3 dimsMinusOne = params.dims - 1.0;
  const vec3 x = clamp(u - 0.5, vec3(0.0), dimsMinusOne);
  const vec3 base = floor(x);
  const vec3 f = x - base;
  const ivec3 i0 = floorIndex(base);
  const ivec3 i1 = min(i0 + 1, ivec3(dimsMinusOne));
  precise vec4 c000 = imageLoad(volumeTexture, ivec3(i0.x, i0.y, i0.z));
  precise vec4 c100 = imageLoad(volumeTexture, ivec3(i1.x, i0.y, i0.z));
  precise vec4 c010 = imageLoad(volumeTexture, ivec3(i0.x, i1.y, i0.z));
  precise vec4 c110 = imageLoad(volumeTexture, ivec3(i1.x, i1.y, i0.z));
  precise vec4 c001 = imageLoad(volumeTexture, ivec3(i0.x, i0.y, i1.z));
  precise vec4 c101 = imageLoad(volumeTexture, ivec3(i1.x, i0.y, i1.z));
  precise vec4 c011 = imageLoad(volumeTexture, ivec3(i0.x, i1.y, i1.z));
  precise vec4 c111 = imageLoad(volumeTexture, ivec3(i1.x, i1.y, i1.z));
  precise vec4 c00 = mix(c000, c100, f.x);
  precise vec4 c10 = mix(c010, c110, f.x);
  precise vec4 c01 = mix(c001, c101, f.x);
  precise vec4 c11 = mix(c011, c111, f.x);
  precise vec4 c0 = mix(c00, c10, f.y);
  precise vec4 c1 = mix(c01, c11, f.y);
  precise vec4 value = mix(c0, c1, f.z);
  return value;
}

// Texel value -> LUT position (unclamped) -> linear interpolation between two entries of table `row`.
float tablePosition(float value) { return value * params.lut_scale + params.lut_offset; }
vec4 lookupTableAt(float position, int row) {
  const float x = clamp(position, 0.0, float(kLutSize - 1u));
  const uint k = min(floorIndex(x), kLutSize - 2u);
  precise vec4 rgba = mix(imageLoad(lutImage, ivec2(k, row)), imageLoad(lutImage, ivec2(k + 1u, row)), x - float(k));
  return rgba;
}
vec4 lookupTable(float value, int row) { return lookupTableAt(tablePosition(value), row); }
// MinIp: (rgb, t) with the transparency t = 1 - alpha interpolated from the entries' own 1 - alpha,
// so that between two fully opaque entries t is 0 exactly (1 - 1 = 0, and mix(0, 0, f) = 0),
// which skipping relies on (SkipRule::Opaque).
vec4 lookupTransparency(float value, int row) {
  const float x = clamp(value * params.lut_scale + params.lut_offset, 0.0, float(kLutSize - 1u));
  const uint k = min(floorIndex(x), kLutSize - 2u);
  const vec4 e0 = imageLoad(lutImage, ivec2(k, row)), e1 = imageLoad(lutImage, ivec2(k + 1u, row));
  precise vec4 t = mix(vec4(e0.rgb, 1.0 - e0.a), vec4(e1.rgb, 1.0 - e1.a), x - float(k));
  return t;
}
// MinIp's start, as if a fully opaque sample of the table's last entry came first: no fully
// opaque sample changes it, taken or skipped.
vec4 minIpStart(int row) { return vec4(imageLoad(lutImage, ivec2(kLutSize - 1u, row)).rgb, 0.0); }
// MinIp's (rgb, t) as the pixel: premultiplied by a = 1 - t.
vec4 minIpPixel(vec4 best) {
  precise float a = 1.0 - best.a;
  return vec4(best.rgb * a, a);
}

// alpha' = 1 - (1 - alpha)^(step / 1 voxel). The base is kept >= 1e-7 so that pow never sees 0
// (undefined for some exponents in GLSL); alpha = 1 then gives alpha' = 1 - 1e-7^step.
float correctOpacity(float alpha, float stepLength) {
  precise float corrected = 1.0 - pow(max(1.0 - alpha, 1.0e-7), stepLength);
  return corrected;
}

// Block of the skip map that holds position u: u_M = u / B (Eqn 5 in unnormalised coordinates),
// clamped to the last block, which also holds the d mod B remainder voxels (the map has
// floor(d / B) blocks per axis). u >= 0 up to rounding, and floorIndex maps tiny negatives to 0 (as int() would).
// B is 1, 2, 4, 8 or 16, so multiplying by 1 / B (from the host, exact) is exact
// and equals the division; a division in the shader may be off by 2.5 ulp in Vulkan.
ivec3 blockOf(vec3 u, float invBlockSize, ivec3 mapMax) {
  return min(floorIndex(u * invBlockSize), mapMax);
}

// Eqn 11 (Eqn 8 when D = 1): the number of steps from sample i, in block `cell` with distance
// D >= 1, to the first sample outside the cube of blocks within Chebyshev distance D - 1 of the
// cell, all of which are empty. Per axis j with r = floor(u_M) - u_M in (-1, 0]:
//   forward (du > 0): (D + r) / du        backward (du < 0): (1 - D + r) / du
// Both are >= 0 (before the rounding margin below). The minimum over the axes is rounded up; at
// least one step is taken: sample i itself lies in the empty cell.
// Why it is exact and safe:
// - Axis-parallel rays (du_j = +0, -0 or below 1e-30, denormals included): that axis never
//   leaves the cube and is left out of the minimum, so 0 * inf = NaN is never formed. At least
//   one axis has |du_j| >= |du| / sqrt(3) > 0 whenever there is more than one sample.
// - n = 1 (step 0): every axis is left out and the skip is all remaining samples (the one
//   sample lies in an empty block).
// - A sample exactly on a block boundary: r = 0; forward skips D blocks' worth, backward with
//   D = 1 gives 0 and so the minimum step of 1 (the next sample is already in the next block).
// - Rounding. No skipped sample may lie outside the cube, by the blockOf() of the very positions
//   the samples use. Those are u_k = fl(front + fl(k step)), within half an ulp of k step plus
//   half an ulp of u_k of the exact front + k step: for coordinates below 2^17 (any volume a
//   device can hold: images are at most 16384 per axis and a split volume at most 8 images
//   deep) that is 2^-7 voxels, 2^-7 / B blocks (block coordinates are u times the exact 1 / B,
//   correctly rounded, so scaling adds nothing beyond the float's own rounding). So u_{i+k}
//   differs from the line u_i + k du through sample i by at most 2^-6 / B blocks. The quotient
//   numerator / du is formed as numerator * (1 / du), the reciprocal once per ray (Vulkan's
//   division is within 2.5 ulp, the product within 0.5): a relative error below 3.5 2^-23 of a
//   quotient whose numerator is below 257 blocks, so less than 2^-13 blocks along the ray. The
//   estimate is therefore made for a cube shrunk by delta = max(2^-7, 2^-5 / B) blocks on every
//   face (skipMargin: 2^-5 for B = 1, 2^-6 for B = 2, 2^-7 for B >= 4, each more than
//   2^-6 / B + 2^-13): numerators D + r - delta and 1 - D + r + delta. Every
//   sample up to the last one skipped then has its line position at least delta inside the cube
//   and its float position inside it. A landing still inside the cube (an undershoot) costs
//   only one more map sample there, which skips on from it. Float positions are monotone in i
//   along each axis, so every skipped
//   sample lies, by the same blockOf() that the occupancy test trusts, in an empty block of the
//   cube; its trilinear footprint lies in that block's apron, whose value range maps to table
//   entries of zero opacity: it is exactly transparent. Every mode therefore enters sampling at
//   the same first sample of an occupied block, so block and Chebyshev ESS take the same volume
//   samples and images equal those without skipping bit for bit.
// - The result is clamped to the remaining sample count before the integer conversion.
// Anisotropic (octant maps): D counts only the blocks ahead of the ray on every axis, so the
// empty region is the box of D blocks from the cell towards the ray's octant, [c, c + D - 1]
// along axes the ray goes up (and those it does not move along) and [c - D + 1, c] along those
// it goes down. The ray leaves that box through the same far faces as the cube, so the estimate
// is the same formula, with the same margin; so too for the column box (extent R along the
// column axis, 1 across it) and any other box of per-axis extents towards the octant.
// - Where blockOf clamps (u a rounding error below 0, or in the last block's d mod B remainder)
//   floor(u_M) may be one block past `cell`: the estimate's faces then move one block in the
//   direction of travel only where the clamped positions can never leave the cube that way
//   (below block 0, beyond the last block), and against it otherwise (an undershoot).
// delta of the rounding argument above, in blocks, for block size B (invBlockSize = 1 / B, exact).
float skipMargin(float invBlockSize) { return max(1.0 / 128.0, invBlockSize * (1.0 / 32.0)); }

// inverseStep = 1 / stepInBlocks per component (inf or huge where |du| < 1e-30: never used).
// The steps (before rounding) to the first sample outside the box of extent[j] >= 1 blocks from
// the cell towards the ray along each axis j (the cube above: extent D on every axis), r =
// floor(u_M) - u_M.
float boxSteps(vec3 r, vec3 stepInBlocks, vec3 inverseStep, vec3 extent, float margin) {
  float steps = 3.0e38;
  for (int j = 0; j < 3; ++j) {
    const float du = stepInBlocks[j];
    if (abs(du) < 1.0e-30) continue;
    const float numerator = du > 0.0 ? extent[j] + r[j] - margin : 1.0 - extent[j] + r[j] + margin;
    steps = min(steps, numerator * inverseStep[j]);
  }
  return steps;
}

uint roundedSkip(RaySegment seg, uint i, float steps) {
  const uint remaining = seg.sampleCount - i;
  const float rounded = ceil(steps);
  return rounded < float(remaining) ? max(floorIndex(rounded), 1u) : remaining;
}

uint chebyshevSkip(RaySegment seg, uint i, vec3 uBlocks, vec3 stepInBlocks, vec3 inverseStep, uint distance,
                   float margin) {
  return roundedSkip(seg, i, boxSteps(floor(uBlocks) - uBlocks, stepInBlocks, inverseStep, vec3(float(distance)), margin));
}

// Anisotropic: two empty boxes ahead of a ray in its octant (core/distance_map.hpp): the cube of
// D blocks and the column of R blocks along params.column_axis, one block across
// (octant_column_runs; its direction along the axis is the octant's, which is the ray's or the
// ray does not move along it). Each estimate is safe on its own by the argument above (the
// faces the ray leaves by are a box's far faces, whatever its extent per axis, with the same
// margin), so the larger is: every skipped sample lies in one of the two empty boxes. Rays
// near the axis crossing the empty side of a surface go R blocks at once where D, limited by
// the surface beside them, would take many short skips.
uint anisotropicSkip(RaySegment seg, uint i, vec3 uBlocks, vec3 stepInBlocks, vec3 inverseStep, uint distance,
                     uint columnRun, vec3 columnMask, float margin) {
  const vec3 r = floor(uBlocks) - uBlocks;
  const float d = float(distance);
  const vec3 column = vec3(1.0) + columnMask * (float(columnRun) - 1.0);  // exact: small integers
  float cube = 3.0e38, along = 3.0e38;
  for (int j = 0; j < 3; ++j) {
    const float du = stepInBlocks[j];
    if (abs(du) < 1.0e-30) continue;
    // The numerators of chebyshevSkip, D + r - margin and 1 - D + r + margin, summed in another
    // order: each sum's rounding (below 2^-16 blocks for |numerator| < 257) is far inside the
    // margin's slack, as for chebyshevSkip's own.
    const float base = du > 0.0 ? r[j] - margin : 1.0 + r[j] + margin;
    const float sign = du > 0.0 ? 1.0 : -1.0;
    cube = min(cube, (base + sign * d) * inverseStep[j]);
    along = min(along, (base + sign * column[j]) * inverseStep[j]);
  }
  return roundedSkip(seg, i, max(cube, along));
}

// Cell skipping (kCellMap, core/cell_map.hpp): whether the sample at u, in block `block` (B = 4)
// whose cell masks are `bits`, may be visible. Its cell is the trilinear footprint's: texels
// floor(x) .. floor(x) + 1 (clamped) with x = u - 0.5 clamped to [0, d - 1], exactly
// sampleVolume's exact path (floorIndex holds x >= 0; x <= d - 1 up to rounding), and lies in
// 4 block - 1 .. 4 block + 3 per axis except in the last block's remainder (fetched as usual).
// The device's linear filter finds its footprint by its own arithmetic: the coordinate
// normalised and back and less half a texel (float rounding: about 1.5 2^-23 u + half an ulp
// of u, below max(d) 2^-21 + 2^-10, so the margin's float part is max(2^-9, max(d) 2^-21)) and,
// on some devices, rounded to its sub-texel precision (kCellMargin = 2^-bits); so that near a
// texel centre its cell may be a neighbour, and the sample is fetched. Elsewhere the filtered
// value, a blend with non-negative weights of the cell's 8 texels, lies in the cell's range.
bool cellVisible(vec3 u, ivec3 block, uvec4 bits) {
  const vec3 x = u - 0.5;
  const ivec3 l = floorIndex(x) - (4 * block - 1);
  if (any(greaterThan(l, ivec3(4)))) return true;
  if (kFilter == kFilterLinear) {
    const vec3 xc = clamp(x, vec3(0.0), params.dims - 1.0);
    const vec3 f = xc - floor(xc);
    const float margin = kCellMargin + max(1.0 / 512.0, params.max_dim * (1.0 / 2097152.0));
    if (any(lessThan(f, vec3(margin))) || any(greaterThan(f, vec3(1.0 - margin)))) return true;
  }
  const uint bit = uint(l.x + 5 * l.y + 25 * l.z);
  return ((bits[bit >> 5u] >> (bit & 31u)) & 1u) != 0u;
}
