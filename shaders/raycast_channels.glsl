// Several channels marched in one ray (after BigVolumeViewer: one shader, every source sampled at
// each position): drawn channel k lies in the volume images from slice channels.slice_offset[k]
// (stacked along z) and has its own table, row k of the table image (a colour times a window, or
// a full transfer function). src/reference/reference_raycaster.cpp is the double twin.
// Expects params, channels (ChannelParams), kChannels, kBlend, kEarlyRayTermination and the
// samplers of raycast_common.glsl.
//
// Per sample, with rgba_k = table_k(value_k) of every drawn channel k:
// - composite: each channel's opacity corrected for the step, a_k = 1 - (1 - alpha_k)^step; the
//   sample's opacity is A = 1 - prod_k (1 - a_k) (independent absorbers), its colour the
//   opacity-weighted mean of the channels' colours, sum_k a_k rgb_k / sum_k a_k; then
//   front-to-back as one channel.
// - minip: per channel the sample of smallest alpha_k (largest t_k = 1 - alpha_k, strictly), the
//   pixel the sum of (rgb_k a_k, a_k) over channels, clamped to 1; fully opaque samples change
//   nothing (skipping follows SkipRule::Opaque).
// - mip: per channel the sample of largest alpha_k (strictly larger: the first of equal maxima),
//   kept premultiplied; the pixel is the sum over channels, clamped to 1 (red plus green is
//   yellow, the fluorescence convention).
// - average, additive: every channel's premultiplied sample summed into one accumulator (so the
//   pixel is the sum over channels), divided by n (average) or weighted by the step length
//   (additive), clamped to 1.
// A sample whose every channel has alpha 0 changes nothing in every mode but minip (each sum or
// product below skips or multiplies by exactly 1, and A = 0 adds nothing; in minip one whose
// every channel has alpha 1 changes nothing), which is what lets skipping pass over blocks where
// every drawn channel's table is transparent (opaque for minip).

// The maxima of MIP (or MinIp's minima, kept as (rgb, t)) summed over channels and clamped (the pixel).
vec4 sumChannelMaxima(vec4 channelMax[kMaxDrawnChannels]) {
  precise vec4 sum = vec4(0.0);
  for (uint k = 0u; k < kChannels; ++k) sum += kBlend == kBlendMinIp ? minIpPixel(channelMax[k]) : channelMax[k];
  return min(sum, vec4(1.0));
}

// Samples every drawn channel at u (the coarse stand-in's slices where `coarse`) and blends the
// sample into `accumulated` (composite, average, additive) or `channelMax` (mip). Returns false
// when no later sample can change the pixel (early ray termination).
// `fetch`: bit k set where channel k may be visible here (SkipMaps::channel_masks); the others'
// samples would map to exactly alpha 0 (t = 0 in minip: exactly opaque), which changes nothing in
// any mode, so they are taken as that without a fetch.
bool blendChannels(vec3 u, bool coarse, uint fetch, float stepLength, inout vec4 accumulated,
                   inout vec4 channelMax[kMaxDrawnChannels]) {
  vec4 c[kMaxDrawnChannels];
  // Packed channels (a volume in memory, never `coarse`): one footprint for all of them, fetched
  // where any channel may be visible; a channel whose bit is clear is still taken as transparent.
  vec4 packed = vec4(0.0);
  if (kPackedChannels && (fetch & ((1u << kChannels) - 1u)) != 0u) packed = sampleVolumePacked(u);
  for (uint k = 0u; k < kChannels; ++k) {
    c[k] = vec4(0.0);
    if ((fetch & (1u << k)) == 0u) continue;
    const float value = kPackedChannels ? packed[k]
                        : coarse        ? sampleCoarse(u * params.coarse_scale, int(channels.coarse_slice_offset[k]))
                                        : sampleVolume(u, int(channels.slice_offset[k]));
    c[k] = kBlend == kBlendMinIp ? lookupTransparency(value, int(k)) : lookupTable(value, int(k));
  }
  if (kBlend == kBlendMinIp) {  // per channel the most transparent sample, (rgb, t)
    bool clear = true;
    for (uint k = 0u; k < kChannels; ++k) {
      if (c[k].a > channelMax[k].a) channelMax[k] = c[k];
      clear = clear && channelMax[k].a >= 1.0;
    }
    return !(kEarlyRayTermination && clear);
  }
  if (kBlend == kBlendMip) {
    bool saturated = true;
    for (uint k = 0u; k < kChannels; ++k) {
      if (c[k].a > channelMax[k].a) channelMax[k] = vec4(c[k].rgb * c[k].a, c[k].a);
      saturated = saturated && channelMax[k].a >= 1.0;
    }
    return !(kEarlyRayTermination && saturated);  // no later sample is larger in any channel
  }
  if (kBlend == kBlendAverage || kBlend == kBlendAdditive) {
    precise vec4 sum = vec4(0.0);
    for (uint k = 0u; k < kChannels; ++k)
      if (c[k].a > 0.0) sum += vec4(c[k].rgb * c[k].a, c[k].a);
    if (kBlend == kBlendAverage) {
      accumulated += sum;
      return true;
    }
    accumulated += sum * stepLength;
    // The sums only grow and are clamped to 1 at the end.
    return !(kEarlyRayTermination && all(greaterThanEqual(accumulated, vec4(1.0))));
  }
  precise float transmitted = 1.0;
  precise float alphaSum = 0.0;
  precise vec3 colour = vec3(0.0);
  for (uint k = 0u; k < kChannels; ++k) {
    if (c[k].a > 0.0) {
      const float a = correctOpacity(c[k].a, stepLength);
      transmitted *= 1.0 - a;
      alphaSum += a;
      colour += a * c[k].rgb;
    }
  }
  precise float alpha = 1.0 - transmitted;
  // alpha > 0 needs some a_k > 0, so alphaSum > 0 and the mean is defined; it is at most 1 per
  // component (rgb <= 1) up to rounding.
  if (alpha > 0.0) {
    precise float weight = (1.0 - accumulated.a) * alpha;
    accumulated.rgb += weight * (colour / alphaSum);
    accumulated.a += weight;
    if (kEarlyRayTermination && accumulated.a >= params.ert_threshold) return false;
  }
  return true;
}
