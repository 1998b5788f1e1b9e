// The isosurface blend mode (kBlendIso; BlendMode::Iso in core/render_settings.hpp, the oracle's
// trace_iso is the twin). Expects raycast.comp's images and maps, raycast_common.glsl and
// raycast_effects.glsl (gradientAt, shade). The iso value is compared as a table position,
// effects.gradient_map.z, against each sample's unclamped value * lut_scale + lut_offset.

bool isoReached(float value) { return value * params.lut_scale + params.lut_offset >= effects.gradient_map.z; }

// Whether the field at u reaches the iso value, and from which level u samples. A block the
// maps mark empty holds no value that reaches it (SkipRule::AtLeast leaves a block occupied
// whenever its range comes within one table entry of the value), so the answer there is "below"
// without a read: the read would say the same (every value in the block, interpolated or not,
// lies below by more than float rounding), and under sparse residency that block's bricks may
// not be bound. So every skipping mode, and none, takes the same decisions.
bool isoReachedAt(vec3 u, ivec3 mapMax, ivec3 octantOffset, out bool coarse) {
  const ivec3 cell = blockOf(u, params.inv_block_size, mapMax);
  coarse = false;
  if (kEmptySpaceSkipping) {
    const uint distance = kAnisotropic ? imageLoad(octantMap, cell + octantOffset).r : imageLoad(skipMap, cell).r;
    if (distance > 0u) return false;
  }
  coarse = kMultiResolution && imageLoad(lodMap, cell).r != 0u;
  return isoReached(coarse ? sampleCoarse(u * params.coarse_scale, 0) : sampleVolume(u, 0));
}

// The table's colour at the iso value (its opacity is not used: the surface is opaque).
vec3 isoColour() {
  const float x = clamp(effects.gradient_map.z, 0.0, float(kLutSize - 1u));
  const uint k = min(floorIndex(x), kLutSize - 2u);
  precise vec3 rgb = mix(imageLoad(lutImage, ivec2(k, 0)).rgb, imageLoad(lutImage, ivec2(k + 1u, 0)).rgb, x - float(k));
  return rgb;
}

// Sample i is the ray's first at or above the iso value (`coarse`: from the stand-in). Unless it
// is the first sample inside the volume and clip (the surface is then the entry face), the
// crossing lies between sample i - 1 (below) and i: kIsoBisections halvings keep the half that
// crosses, the midpoints from the same index arithmetic in every mode. The point kept is always
// one found at or above the value, so it lies in an occupied block, whose apron (2 voxels with
// gradients) the gradient's reads stay inside. Returns the shaded, opaque pixel.
vec4 isoSurface(RaySegment seg, uint i, bool coarse, ivec3 mapMax, ivec3 octantOffset, vec3 towardsEye) {
  precise vec3 above = seg.front + float(i) * seg.step;
  if (i > seg.firstSample) {
    precise vec3 below = seg.front + float(i - 1u) * seg.step;
    for (uint k = 0u; k < kIsoBisections; ++k) {
      precise vec3 middle = 0.5 * (below + above);
      bool middleCoarse;
      if (isoReachedAt(middle, mapMax, octantOffset, middleCoarse)) {
        above = middle;
        coarse = middleCoarse;
      } else {
        below = middle;
      }
    }
  }
  return vec4(shade(isoColour(), gradientAt(above, coarse), towardsEye), 1.0);
}
