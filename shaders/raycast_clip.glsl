// Clipping (issue 28 item 6): the twin of core/clip.cpp (clip_interval, clip_sample_range),
// which the CPU oracle runs in double precision. Expects `params` and `effects` (EffectParams'
// clip_* fields, texel space) and RaySegment from raycast_common.glsl.
//
// The clip only restricts which samples of the unclipped segment a ray takes: samples
// seg.firstSample .. seg.sampleCount - 1, each still at seg.front + i seg.step (Eqn 4 with the
// global index), so every sample taken is the same point, with the same bits, as without the
// clip; a ray the clip does not cut (its interval holds [sFront, sBack], decided by comparison,
// not by rounded quotients) takes exactly the unclipped samples. Skipping (chebyshevSkip and the
// others) counts the remaining samples as sampleCount - i, so it stops at the clipped end, and
// from any start it enters sampling at the same occupied samples as --ess none: skipping stays
// exact under clipping.
//
// Why the numbers are safe:
// - Slab test: intersectVolume's, with the same guard for axis-parallel rays (|d_j| < 1e-20:
//   inside for all s or none, 1 / 0 never formed). A box face the volume shares gives its s.
// - Planes: m is a unit normal (texel_clip), so |b| = |m . d| <= 1 and a is a distance in texels
//   (below ~1e5 for any sane scene); |b| < 1e-20 is taken as parallel (inside for all s or none),
//   otherwise s = -a / b is finite (below 1e25), and min/max with it never meets a NaN.
// - Indices: the quotients (c - sFront) (n - 1) / (sBack - sFront) have sBack > sFront
//   (intersectVolume's test) and are clamped to [0, n] before the conversion to uint.
// - A sample within rounding of a clip face may be in on the device and out in the oracle (or
//   the other way); that changes one sample of a ray, as a face through a sample would.
bool clipSegment(vec3 origin, vec3 direction, inout RaySegment seg) {
  float cNear = 0.0;
  float cFar = 3.0e38;
  if (effects.clip_counts.y != 0u) {
    const vec3 lo = effects.clip_box_lo.xyz, hi = effects.clip_box_hi.xyz;
    for (int j = 0; j < 3; ++j) {
      if (abs(direction[j]) < 1.0e-20) {
        if (origin[j] < lo[j] || origin[j] > hi[j]) return false;
      } else {
        const float inv = 1.0 / direction[j];
        const float s0 = (lo[j] - origin[j]) * inv;
        const float s1 = (hi[j] - origin[j]) * inv;
        cNear = max(cNear, min(s0, s1));
        cFar = min(cFar, max(s0, s1));
      }
    }
  }
  for (uint k = 0u; k < effects.clip_counts.x; ++k) {
    const vec4 plane = effects.clip_planes[k];
    const float a = dot(plane.xyz, origin) + plane.w;
    const float b = dot(plane.xyz, direction);
    if (abs(b) < 1.0e-20) {
      if (a < 0.0) return false;
      continue;
    }
    const float s = -a / b;
    if (b > 0.0) cNear = max(cNear, s);
    else cFar = min(cFar, s);
  }
  if (!(cFar >= cNear)) return false;
  const uint n = seg.sampleCount;
  if (n < 2u) return cNear <= seg.sFront && seg.sFront <= cFar;  // the one sample at the front
  const float scale = float(n - 1u) / (seg.sBack - seg.sFront);
  const float last = float(n);
  const uint first = cNear <= seg.sFront ? 0u : uint(clamp(ceil((cNear - seg.sFront) * scale), 0.0, last));
  uint end = cFar >= seg.sBack ? n : uint(clamp(floor((cFar - seg.sFront) * scale) + 1.0, 0.0, last));
  if (cFar < seg.sFront) end = 0u;
  seg.firstSample = first;
  seg.sampleCount = max(end, first);
  return end > first;
}
