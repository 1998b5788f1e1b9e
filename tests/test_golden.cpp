// Golden images (after Filament's backend tests): tiny PNGs committed beside the tests
// (tests/golden/*.png, 64x64) that the ray caster must reproduce exactly, one per skipping mode
// and effect, and one for the linear filter (the quality mode; its bits are lavapipe's
// filtering, so it checks that the mode stays what it was and that skipping keeps it exact). The oracle tests compare the shader with the CPU oracle, so a change made to both
// would pass them; these fail on any change of the exact mode's bits. On a mismatch the actual
// image and an amplified difference are written next to the test's temporary files and named.
//
// Regenerate (after a change that is meant to alter the images, and say so in the commit):
//   SPARSECAST_UPDATE_GOLDEN=1 build/tests/gpu_tests --gtest_filter='Golden.*'
// The images are lavapipe's (CI's device); on another device the test is skipped with a reason.
#include <filesystem>
#include <string>

#include "core/camera.hpp"
#include "core/effects.hpp"
#include "gpu_test_support.hpp"
#include "render/volume_renderer.hpp"
#include "shared_types.h"

namespace fs = std::filesystem;
using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

struct GoldenCase {
  const char* name;
  EssMode ess;
  bool shading = false, gradient_opacity = false, jitter = false;
  Filter filter = Filter::Exact;
  BlendMode blend = BlendMode::Composite;
};

// The 8-bit RGBA bytes a PNG of the image holds (write_png drops alpha: 255 here).
std::vector<uint8_t> png_bytes(const ImageRGBA& image) {
  std::vector<uint8_t> out(size_t(image.width) * image.height * 4);
  for (size_t p = 0; p < size_t(image.width) * image.height; ++p) {
    for (int c = 0; c < 3; ++c) out[p * 4 + c] = quantize_channel(image.pixels[p * 4 + c]);
    out[p * 4 + 3] = 255;
  }
  return out;
}

class Golden : public GpuTest, public ::testing::WithParamInterface<GoldenCase> {};

}  // namespace

TEST_P(Golden, TheExactModeReproducesTheCommittedImage) {
  gpu::Context& context = shared_context();
  if (!context.is_cpu_device())
    GTEST_SKIP() << "golden images are lavapipe's; this device is '" << context.device_name() << "'";
  const GoldenCase& g = GetParam();
  SynthOptions o;
  o.shape = SynthShape::Blobs;
  o.dims = {40, 36, 32};
  o.occupancy = 0.12;
  o.seed = 5;
  const DenseVolume volume = synth_volume(o);
  const auto [lo, hi] = value_range(volume);
  const ValueMapping mapping = make_value_mapping(volume.info.type, lo, hi, shader::kLutSize);
  RenderSettings s = settings(64, 64, 1.0);
  s.ess = g.ess;
  s.filter = g.filter;
  s.blend = g.blend;
  s.iso_value = lo + 0.45 * (hi - lo);  // read by BlendMode::Iso only
  s.effects.shading = g.shading;
  s.effects.gradient_opacity = g.gradient_opacity;
  if (g.gradient_opacity) s.effects.gradient_points = {{0.0, 0.2}, {0.25 * (hi - lo), 1.0}};
  s.effects.jitter = g.jitter;
  s.effects.jitter_seed = 7;
  Camera cam = default_view(volume.info.extent());
  const ViewRays rays = make_view_rays(cam, volume.info.spacing, s.width, s.height);
  VolumeRenderer renderer(context);
  renderer.upload_volume(volume, mapping);
  renderer.set_lut(build_lut(colourful(lo, hi), mapping, shader::kLutSize));
  const ImageRGBA image = renderer.render(rays, s);
  const std::vector<uint8_t> actual = png_bytes(image);

  const fs::path golden = fs::path(SPARSECAST_SOURCE_DIR) / "tests" / "golden" / (std::string(g.name) + ".png");
  if (const char* update = std::getenv("SPARSECAST_UPDATE_GOLDEN"); update && std::string(update) == "1") {
    fs::create_directories(golden.parent_path());
    write_png(image, golden.string());
    GTEST_SKIP() << "wrote " << golden;
  }
  ASSERT_TRUE(fs::exists(golden)) << golden << " is missing (SPARSECAST_UPDATE_GOLDEN=1 writes it)";
  unsigned w = 0, h = 0;
  const std::vector<uint8_t> expected = read_png_rgba8(golden.string(), w, h);
  ASSERT_EQ(w, image.width);
  ASSERT_EQ(h, image.height);
  size_t differing = 0;
  ImageRGBA diff(w, h);
  for (size_t p = 0; p < size_t(w) * h; ++p) {
    bool off = false;
    for (int c = 0; c < 3; ++c) {
      const int d = std::abs(int(actual[p * 4 + c]) - int(expected[p * 4 + c]));
      off = off || d != 0;
      diff.pixels[p * 4 + c] = std::min(1.0f, float(d) * 16.0f / 255.0f);  // a step of 1 shows
    }
    differing += off;
  }
  if (differing) {
    const fs::path dir = fs::path(::testing::TempDir());
    const fs::path got = dir / (std::string(g.name) + ".actual.png"), amplified = dir / (std::string(g.name) + ".diff.png");
    write_png(image, got.string());
    write_png(diff, amplified.string());
    ADD_FAILURE() << differing << " of " << w * h << " pixels differ from " << golden << "; the image: " << got
                  << ", the difference x16: " << amplified;
  }
  // Skipping never changes a bit: every mode against the same no-skipping image.
  if (g.ess != EssMode::None) {
    RenderSettings none = s;
    none.ess = EssMode::None;
    EXPECT_EQ(png_bytes(renderer.render(rays, none)), actual) << "skipping changed the image";
  }
}

INSTANTIATE_TEST_SUITE_P(
    Modes, Golden,
    ::testing::Values(GoldenCase{"none", EssMode::None}, GoldenCase{"block", EssMode::Block},
                      GoldenCase{"chebyshev", EssMode::Chebyshev}, GoldenCase{"anisotropic", EssMode::Anisotropic},
                      GoldenCase{"chebyshev_shading", EssMode::Chebyshev, true},
                      GoldenCase{"chebyshev_gradient_opacity", EssMode::Chebyshev, false, true},
                      GoldenCase{"chebyshev_jitter", EssMode::Chebyshev, false, false, true},
                      GoldenCase{"chebyshev_linear", EssMode::Chebyshev, false, false, false, Filter::Linear},
                      GoldenCase{"chebyshev_shading_linear", EssMode::Chebyshev, true, false, false, Filter::Linear},
                      GoldenCase{"mip_anisotropic", EssMode::Anisotropic, false, false, false, Filter::Exact, BlendMode::Mip},
                      GoldenCase{"average_chebyshev", EssMode::Chebyshev, false, false, false, Filter::Exact,
                                 BlendMode::Average},
                      GoldenCase{"additive_block", EssMode::Block, false, false, false, Filter::Exact, BlendMode::Additive},
                      GoldenCase{"minip_chebyshev", EssMode::Chebyshev, false, false, false, Filter::Exact, BlendMode::MinIp},
                      GoldenCase{"iso_anisotropic", EssMode::Anisotropic, true, false, false, Filter::Exact, BlendMode::Iso}),
    [](const ::testing::TestParamInfo<GoldenCase>& info) { return std::string(info.param.name); });
