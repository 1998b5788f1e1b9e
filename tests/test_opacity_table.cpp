// --opacity-correction table (RenderSettings::opacity_table), the quality mode of issue 31 item 1:
// the table's opacity corrected once for the view's nominal step instead of a pow per sample.
// Within the mode skipping stays exact (bit-identical float images for every ESS mode); against
// the exact correction and the CPU oracle the image differs, but by little; the exact mode on
// the same renderer afterwards gets its own bits back (the uncorrected table is restored).
#include <gtest/gtest.h>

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
