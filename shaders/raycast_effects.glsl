// Optional effects of the ray caster (issue 6), each behind a specialisation constant of
// raycast.comp. src/reference/reference_raycaster.cpp has the double-precision twins.
// Expects `params`, `effects` (EffectParams) and sampleVolume().

// Central differences of the sampled field at u +- 1 voxel per axis, per world unit. Near the
// faces sampleVolume clamps its footprint, so the difference there is one-sided in effect but
// always finite. Reads texels up to 2 voxels beyond u's block (kEffectApronVoxels). A sample
// drawn from the coarse stand-in (multi-resolution) takes its differences on the coarse level,
// at +-1 coarse voxel (1 / scale fine voxels), whose footprint the residency plan grows by one
// coarse voxel (SampleApron): all seven reads come from the level the sample itself came from.
vec3 gradientAt(vec3 u, bool coarse) {
  if (kMultiResolution && coarse) {
    const vec3 c = u * params.coarse_scale;
    precise float cx = sampleCoarse(c + vec3(1.0, 0.0, 0.0), 0) - sampleCoarse(c - vec3(1.0, 0.0, 0.0), 0);
    precise float cy = sampleCoarse(c + vec3(0.0, 1.0, 0.0), 0) - sampleCoarse(c - vec3(0.0, 1.0, 0.0), 0);
    precise float cz = sampleCoarse(c + vec3(0.0, 0.0, 1.0), 0) - sampleCoarse(c - vec3(0.0, 0.0, 1.0), 0);
    precise vec3 gc = vec3(cx, cy, cz) * (0.5 * params.coarse_scale) / effects.spacing.xyz;
    return gc;
  }
  precise float gx = sampleVolume(u + vec3(1.0, 0.0, 0.0), 0) - sampleVolume(u - vec3(1.0, 0.0, 0.0), 0);
  precise float gy = sampleVolume(u + vec3(0.0, 1.0, 0.0), 0) - sampleVolume(u - vec3(0.0, 1.0, 0.0), 0);
  precise float gz = sampleVolume(u + vec3(0.0, 0.0, 1.0), 0) - sampleVolume(u - vec3(0.0, 0.0, 1.0), 0);
  precise vec3 g = vec3(gx, gy, gz) * 0.5 / effects.spacing.xyz;
  return g;
}

// |g| without overflow or underflow of the squares: scaled by the largest component first (a
// float square overflows above |g| ~ 1.8e19, far inside the range of float data). Infinite only
// when |g| itself exceeds the float range, then the callers take their defined limits.
float gradientLength(vec3 g) {
  const float m = max(max(abs(g.x), abs(g.y)), abs(g.z));
  return m > 0.0 && !isinf(m) ? m * length(g / m) : m;
}

// The 2D transfer function at (value, |grad| in data units per world unit): each row's 1D table
// read as lookupTable reads the 1D one, and the two rows around the magnitude mixed
// linearly (clamped to the first and last row).
vec4 lookupTransfer2D(float value, float magnitude) {
  const float x = clamp(value * params.lut_scale + params.lut_offset, 0.0, float(kLutSize - 1u));
  const uint k = min(floorIndex(x), kLutSize - 2u);
  const float f = x - float(k);
  const uint rows = effects.transfer_2d.x;
  uint r = 0u;
  while (r + 1u < rows && magnitude >= effects.transfer_2d_gradients[(r + 1u) >> 2u][(r + 1u) & 3u]) ++r;
  precise vec4 a = mix(lut2d[r * kLutSize + k], lut2d[r * kLutSize + k + 1u], f);
  if (r + 1u >= rows) return a;
  const float g0 = effects.transfer_2d_gradients[r >> 2u][r & 3u];
  const float g1 = effects.transfer_2d_gradients[(r + 1u) >> 2u][(r + 1u) & 3u];
  // magnitude < g1 here; below the first row (magnitude < g0) t clamps to 0. g1 > g0 (validated).
  const float t = clamp((magnitude - g0) / (g1 - g0), 0.0, 1.0);
  precise vec4 b = mix(lut2d[(r + 1u) * kLutSize + k], lut2d[(r + 1u) * kLutSize + k + 1u], f);
  precise vec4 rgba = mix(a, b, t);
  return rgba;
}

// Opacity factor for a gradient magnitude: the table interpolated linearly, clamped at its ends.
float gradientOpacity(float magnitude) {
  const float x = clamp(magnitude * effects.gradient_map.x, 0.0, float(kGradientLutSize - 1u));
  const uint k = min(floorIndex(x), kGradientLutSize - 2u);
  const float a = effects.gradient_lut[k >> 2u][k & 3u];
  const float b = effects.gradient_lut[(k + 1u) >> 2u][(k + 1u) & 3u];
  precise float factor = mix(a, b, x - float(k));
  return factor;
}

// Blinn-Phong, two-sided (the normal is turned towards the eye): rgb (ambient + diffuse sum of
// n.l) + specular sum of (n.h)^shininess, per light colour. Safe cases:
// - no gradient (largest component 0 or below 1e-30, e.g. inside a uniform region), or one
//   beyond the float range (differences of values near +-3.4e38): no normal, the sample is lit
//   as if it faced every light (ambient + diffuse, no highlight), a defined and finite colour
//   (NaN never reaches here: the texels are finite);
// - a light exactly opposite the eye (l + v = 0): no half vector, no highlight;
// - pow(0, s) with s >= 1 (validated on the host) is 0.
vec3 shade(vec3 rgb, vec3 gradient, vec3 towardsEye) {
  const vec4 m = effects.material;
  // The normal from the gradient scaled by its largest component (see gradientLength): exact
  // for any finite gradient. None (zero, below 1e-30, or beyond the float range): the defined
  // no-normal case below.
  const float largest = max(max(abs(gradient.x), abs(gradient.y)), abs(gradient.z));
  vec3 lit = vec3(m.x);
  vec3 highlight = vec3(0.0);
  if (!(largest > 1.0e-30) || isinf(largest)) {
    for (uint l = 0u; l < effects.counts.x; ++l) lit += m.y * effects.light_colour[l].rgb;
    return rgb * lit;
  }
  vec3 n = normalize(gradient / largest);
  if (dot(n, towardsEye) < 0.0) n = -n;
  for (uint l = 0u; l < effects.counts.x; ++l) {
    const vec3 towardsLight = effects.light_direction[l].w != 0.0 ? towardsEye : effects.light_direction[l].xyz;
    const vec3 colour = effects.light_colour[l].rgb;
    lit += m.y * max(dot(n, towardsLight), 0.0) * colour;
    const vec3 h = towardsLight + towardsEye;
    const float hl = length(h);
    if (hl > 1.0e-6) highlight += m.z * pow(max(dot(n, h) / hl, 0.0), m.w) * colour;
  }
  return rgb * lit + highlight;
}

// A 32-bit integer hash (Chris Wellons' lowbias32), the same on the host (jitter_offset).
uint hashU32(uint x) {
  x ^= x >> 16u;
  x *= 0x7feb352du;
  x ^= x >> 15u;
  x *= 0x846ca68bu;
  x ^= x >> 16u;
  return x;
}

// Jittered ray start: the samples move forward by j in [0, 1) steps, j a hash of the pixel and
// the seed with 24 bits (exact in float). The last sample would then pass the back face, so a
// jittered ray takes n - 1 samples, all inside the segment. Rays of one sample are left alone
// (step 0). Skipping reads positions from the same front and step, so it stays exact.
void jitterSegment(uvec2 pixel, inout RaySegment seg) {
  if (seg.sampleCount < 2u) return;
  const float j = float(hashU32(pixel.x ^ hashU32(pixel.y ^ hashU32(effects.counts.y))) >> 8u) * (1.0 / 16777216.0);
  precise vec3 front = seg.front + j * seg.step;
  seg.front = front;
  seg.sampleCount -= 1u;
}
