// --opacity-correction table (RenderSettings::opacity_table), the quality mode of issue 31 item 1:
// the table's opacity corrected once for the view's nominal step instead of a pow per sample.
// Within the mode skipping stays exact (bit-identical float images for every ESS mode); against
// the exact correction and the CPU oracle the image differs, but by little; the exact mode on
// the same renderer afterwards gets its own bits back (the uncorrected table is restored).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "gpu_test_support.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"
#include "test_helpers.hpp"
#include "util/error.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

// RMSE over the colour channels (the PNG's), floats in [0, 1].
double rmse(const ImageRGBA& a, const ImageRGBA& b) {
  double sum = 0;
  size_t n = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i)
    if ((i & 3) != 3) sum += (double(a.pixels[i]) - b.pixels[i]) * (double(a.pixels[i]) - b.pixels[i]), ++n;
  return std::sqrt(sum / double(n));
}

class OpacityTable : public GpuTest {};

}  // namespace

TEST_F(OpacityTable, SkipsExactlyDiffersLittleAndLeavesTheExactModeAlone) {
  // A dense, semi-transparent volume: many samples composite, so the correction matters.
  const auto [volume, lo, hi, mapping, lut] = semi_transparent(synth(SynthShape::Blobs, {44, 40, 36}, VoxelType::UInt8, 0.5, 7));
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(volume, mapping, 2);
  renderer.set_lut(lut);
  const ViewRays rays = skipping_views(volume.info, 48, 40)[0];
  RenderSettings s = settings(48, 40, 1.7);
  const ImageRGBA exact = renderer.render(rays, s);
  s.opacity_table = true;
  ImageRGBA table[3];
  const EssMode modes[3] = {EssMode::None, EssMode::Chebyshev, EssMode::Anisotropic};
  for (int m = 0; m < 3; ++m) {
    s.ess = modes[m];
    table[m] = renderer.render(rays, s);
  }
  for (int m = 1; m < 3; ++m)
    EXPECT_TRUE(same_bits(table[0], table[m])) << ess_mode_name(modes[m]) << " changed the table mode's image";
  // A different image (the mode does change the arithmetic), close to the exact one and the
  // oracle in RMSE. Not pixel by pixel: a perspective ray near the volume's edge takes few
  // samples, and Eqn 2's rounding up makes its step much shorter than the nominal one.
  EXPECT_FALSE(same_bits(exact, table[0]));
  const ImageRGBA oracle = reference_render(volume, lut, mapping, rays, settings(48, 40, 1.7)).image;
  const double to_exact = rmse(exact, table[0]), to_oracle = rmse(oracle, table[0]), exact_to_oracle = rmse(oracle, exact);
  std::printf("[ opacity table ] RMSE vs exact %.5f, vs oracle %.5f (exact vs oracle %.5f)\n", to_exact, to_oracle, exact_to_oracle);
  EXPECT_LE(to_exact, 0.015);
  EXPECT_LE(to_oracle, 0.015);
  // Back to the exact mode on the same renderer: the same bits as its first frame.
  s.opacity_table = false;
  s.ess = EssMode::None;
  EXPECT_TRUE(same_bits(exact, renderer.render(rays, s)));
}

TEST_F(OpacityTable, OnlyForCompositing) {
  RenderSettings s = settings(8, 8);
  s.opacity_table = true;
  s.blend = BlendMode::Mip;
  EXPECT_THROW(validate(s), Error);
  s.blend = BlendMode::Composite;
  EXPECT_NO_THROW(validate(s));
}

namespace {
class TablePrefix : public GpuTest {};
}  // namespace

// The table's transparent prefix (EffectParams::table_prefix): a one-channel sample whose table
// position lies below it is taken as exactly transparent without the table being read. A table
// whose first n = 0.4 kLutSize entries have opacity 0 and entry n on 0.6 must give the bits of
// the same table with entry 0 made visible (no prefix: every sample reads the table), where no
// sample's position reaches entry 1 (the mapping starts below the data). Positions in
// [n - 1, n) have opacity 0.6 f; a prefix that reached past n - 1 would lose them.
TEST_F(TablePrefix, SamplesBelowItAreTheTablesOwnTransparentOnes) {
  const DenseVolume volume = synth(SynthShape::Blobs, {40, 36, 32}, VoxelType::UInt8, 0.4, 3);
  const auto [lo, hi] = value_range(volume);
  // Texel value lo at table position 0.05 (kLutSize - 1): entries 0 and 1 are never read.
  const ValueMapping mapping = make_value_mapping(volume.info.type, lo - 0.053 * (hi - lo), hi, shader::kLutSize);
  const uint32_t n = 2 * shader::kLutSize / 5;
  std::vector<float> prefixed(4 * size_t(shader::kLutSize));
  for (uint32_t k = 0; k < shader::kLutSize; ++k) {
    const float t = float(k) / float(shader::kLutSize - 1);
    prefixed[4 * k + 0] = t, prefixed[4 * k + 1] = 1.0f - t, prefixed[4 * k + 2] = 0.5f;
    prefixed[4 * k + 3] = k < n ? 0.0f : 0.6f;
  }
  std::vector<float> open = prefixed;
  open[3] = 0.5f;  // entry 0 visible: no transparent prefix
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(volume, mapping, 2);
  size_t compared = 0;
  for (const ViewRays& rays : skipping_views(volume.info, 48, 40))
    for (const BlendMode mode : {BlendMode::Composite, BlendMode::Mip, BlendMode::Average, BlendMode::Additive})
      for (const Filter filter : {Filter::Exact, Filter::Linear})
        for (const EssMode ess : {EssMode::None, EssMode::Anisotropic})
          for (const bool shading : {false, true}) {
            if (shading && mode != BlendMode::Composite) continue;
            RenderSettings s = settings(48, 40, 1.7);
            s.blend = mode, s.filter = filter, s.ess = ess, s.effects.shading = shading;
            renderer.set_lut(open);
            const ImageRGBA expected = renderer.render(rays, s);
            renderer.set_lut(prefixed);
            const ImageRGBA image = renderer.render(rays, s);
            const std::string what = std::string(blend_mode_name(mode)) + ", " + filter_name(filter) +
                                     ", " + ess_mode_name(ess) + (shading ? ", shading" : "");
            ASSERT_GT(std::count_if(expected.pixels.begin(), expected.pixels.end(), [](float v) { return v > 0.0f; }), 200)
                << what;
            EXPECT_TRUE(same_bits(expected, image)) << what << ": max 8-bit difference " << max_diff_8bit(expected, image);
            ++compared;
          }
  EXPECT_EQ(compared, 40u);
}
