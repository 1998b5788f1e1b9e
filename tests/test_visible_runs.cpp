// Visible runs (kSpecVisibleRuns, issue 31 item 1): on a dense volume, a sample after a visible
// one is taken without reading the skip map. Skipping must stay exact: every ESS mode with the
// runs gives the float image of no skipping, bit for bit, at every block size, in the exact and
// the table opacity correction, with a semi-transparent table and with an opaque one (rays that
// end behind a surface). The variant is chosen for a dense, single-channel, composite volume.
#include <gtest/gtest.h>

#include <cstring>

#include "gpu_test_support.hpp"
#include "render/volume_renderer.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class VisibleRuns : public GpuTest {};

}  // namespace

TEST_F(VisibleRuns, SkipExactlyAtEveryBlockSize) {
  // Blobs in empty space, semi-transparent (opacity at most 0.29): rays cross visible matter,
  // leave it into empty blocks and skip again, so the runs and the map alternate.
  // And the same blobs opaque at the top of their range: rays end behind the surface.
  const auto [volume, lo, hi, mapping, lut] = semi_transparent(synth(SynthShape::Blobs, {44, 40, 36}, VoxelType::UInt8, 0.3, 11));
  const std::vector<float> opaque = build_lut(TransferFunction::ramp(lo + 0.2 * (hi - lo), hi), mapping, shader::kLutSize);
  for (unsigned block : {1u, 2u, 4u}) {
    VolumeRenderer renderer(shared_context());
    renderer.upload_volume(volume, mapping, block);
    for (const bool semi : {true, false}) {
      renderer.set_lut(semi ? lut : opaque);
      for (const ViewRays& rays : skipping_views(volume.info, 48, 40)) {
        for (bool table : {false, true}) {
          RenderSettings s = settings(48, 40, 1.7);
          s.opacity_table = table;
          s.ess = EssMode::None;
          const ImageRGBA reference = renderer.render(rays, s);
          EXPECT_FALSE(renderer.last_variant().visible_runs);  // nothing to skip: no runs
          for (EssMode mode : {EssMode::Chebyshev, EssMode::Anisotropic}) {
            s.ess = mode;
            const ImageRGBA image = renderer.render(rays, s);
            EXPECT_TRUE(renderer.last_variant().visible_runs) << "B = " << block;
            EXPECT_TRUE(same_bits(reference, image)) << ess_mode_name(mode) << " with visible runs changed the image, B = "
                                                     << block << ", table " << table << ", semi-transparent " << semi;
            // The runs are what is tested: through the semi-transparent blobs the map is read at
            // fewer samples than are taken.
            const FrameCounters c = renderer.count(rays, s);
            EXPECT_GT(c.volume_samples, 0u);
            if (semi) EXPECT_LT(c.map_samples, c.volume_samples) << ess_mode_name(mode) << ", B = " << block;
          }
        }
      }
    }
  }
}

TEST_F(VisibleRuns, ForEveryTableButNotOtherBlends) {
  const auto [volume, lo, hi, mapping, lut] = semi_transparent(synth(SynthShape::Blobs, {24, 20, 18}, VoxelType::UInt8, 0.3, 5));
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(volume, mapping, 1);
  const ViewRays rays = skipping_views(volume.info, 16, 16)[0];
  RenderSettings s = settings(16, 16, 1.0);
  s.ess = EssMode::Anisotropic;
  // Opacity 1 at the top of the range (rays end behind the surface): the runs too.
  renderer.set_lut(build_lut(TransferFunction::ramp(lo + 0.2 * (hi - lo), hi), mapping, shader::kLutSize));
  renderer.render(rays, s);
  EXPECT_TRUE(renderer.last_variant().visible_runs);
  renderer.set_lut(lut);
  renderer.render(rays, s);
  EXPECT_TRUE(renderer.last_variant().visible_runs);
  s.blend = BlendMode::Mip;
  renderer.render(rays, s);
  EXPECT_FALSE(renderer.last_variant().visible_runs);
}
