#pragma once
// Shared pieces of the GPU tests: one Vulkan context per test binary, and a fixture that fails
// any test after which the validation layer has reported an error.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <tuple>
#include <vector>

#include "core/camera.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/synth.hpp"
#include "core/transfer_function.hpp"
#include "gpu/context.hpp"
#include "shared_types.h"  // shader::kLutSize
#include "test_helpers.hpp"

namespace sparsecast::test_support {

inline gpu::Context& shared_context() {
  static std::unique_ptr<gpu::Context> context = std::make_unique<gpu::Context>(gpu::ContextOptions{});
  return *context;
}

class GpuTest : public ::testing::Test {
 protected:
  void TearDown() override {
    EXPECT_EQ(shared_context().validation_errors(), 0u) << "Vulkan validation reported errors";
  }
};

inline TransferFunction colourful(double lo, double hi) {
  const double w = hi - lo;
  TransferFunction tf;
  tf.points = {{lo + 0.2 * w, {0, 0, 1, 0}},   {lo + 0.35 * w, {0, 1, 0, 0.3}},
               {lo + 0.5 * w, {1, 1, 0, 0.05}}, {lo + 0.7 * w, {1, 0, 0, 0.8}},
               {lo + 0.9 * w, {1, 1, 1, 1}}};
  return tf;
}

inline RenderSettings settings(unsigned w, unsigned h, double f = 1.0, bool ert = true) {
  RenderSettings s;
  s.width = w;
  s.height = h;
  s.sampling = f;
  s.early_ray_termination = ert;
  return s;
}

// The largest difference of two images in 8-bit PNG steps over the colour channels (alpha is not
// in the PNG).
// A volume and the semi-transparent table of the dense-path tests (visible runs, the opacity
// table): opacity from a fifth of the value range up to a third at its top (the ramp ends at
// hi + 2 (hi - lo)), so that rays composite many samples and none is opaque.
struct TabledVolume {
  DenseVolume volume;
  double lo = 0, hi = 0;
  ValueMapping mapping;
  std::vector<float> lut;
};
inline TabledVolume semi_transparent(DenseVolume volume) {
  TabledVolume t;
  std::tie(t.lo, t.hi) = value_range(volume);
  t.mapping = make_value_mapping(volume.info.type, t.lo, t.hi, shader::kLutSize);
  t.lut = build_lut(TransferFunction::ramp(t.lo + 0.2 * (t.hi - t.lo), t.hi + 2.0 * (t.hi - t.lo)), t.mapping,
                    shader::kLutSize);
  t.volume = std::move(volume);
  return t;
}

// The same floats, bit for bit (exact modes: skipping never changes a bit).
inline bool same_bits(const ImageRGBA& a, const ImageRGBA& b) {
  return a.width == b.width && a.height == b.height && a.pixels.size() == b.pixels.size() &&
         std::memcmp(a.pixels.data(), b.pixels.data(), a.pixels.size() * sizeof(float)) == 0;
}

inline int max_diff_8bit(const ImageRGBA& a, const ImageRGBA& b) {
  int worst = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i)
    if ((i & 3) != 3)
      worst = std::max(worst, std::abs(int(quantize_channel(a.pixels[i])) - int(quantize_channel(b.pixels[i]))));
  return worst;
}

// Perspective rays from `eye` towards `at` (texel space, unit spacing).
inline ViewRays perspective(Vec3 eye, Vec3 at, Vec3 up, double fov, unsigned w, unsigned h) {
  Camera c;
  c.eye = eye;
  c.at = at;
  c.up = up;
  c.fov_deg = fov;
  return make_view_rays(c, {1, 1, 1}, w, h);
}

// The two views the skipping tests take of a volume: the default view, and a perspective from
// above a corner (rays through every octant's mix of signs).
inline std::array<ViewRays, 2> skipping_views(const VolumeInfo& info, unsigned w, unsigned h) {
  const Vec3 extent = info.extent(), centre = extent * 0.5;
  return {make_view_rays(default_view(extent), info.spacing, w, h),
          perspective(centre + Vec3{0.3, -0.8, 0.5} * (2.0 * length(extent)), centre, {0, 0, 1}, 35, w, h)};
}

}  // namespace sparsecast::test_support
