// Checks of the CPU oracle against closed-form results, so that the oracle itself is trusted
// before the GPU is compared with it.
#include <gtest/gtest.h>

#include <cmath>

#include "core/synth.hpp"
#include "reference/reference_raycaster.hpp"
#include "shared_types.h"

using namespace sparsecast;

namespace {

DenseVolume constant_volume(Dims dims, uint8_t value) {
  DenseVolume v;
  v.info.dims = dims;
  v.data.assign(v.info.byte_size(), value);
  return v;
}

ReferenceResult render_constant(double alpha, double sampling, Dims dims, bool ert = false) {
  const DenseVolume v = constant_volume(dims, 100);
  TransferFunction tf;
  tf.points = {{0, {1, 0.5, 0.25, alpha}}};
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  RenderSettings s;
  s.width = s.height = 8;
  s.sampling = sampling;
  s.early_ray_termination = ert;
  const Camera cam = axis_view("+z", v.info.extent(), s.width, s.height);
  return reference_render(v, build_lut(tf, mapping, shader::kLutSize), mapping,
                          make_view_rays(cam, v.info.spacing, s.width, s.height), s);
}

}  // namespace

TEST(Reference, UniformSlabMatchesClosedForm) {
  // Along +z through a 16^3 volume: n = ceil(16 f) samples, step 16 / (n - 1) voxels each, so
  // accumulated opacity is 1 - (1 - alpha)^(n * step).
  for (double f : {1.0, 2.0, 0.5, 3.7}) {
    const double alpha = 0.05;
    const auto r = render_constant(alpha, f, {16, 16, 16});
    const double n = std::ceil(16.0 * f);
    const double expected = 1.0 - std::pow(1.0 - alpha, n * 16.0 / (n - 1.0));
    EXPECT_NEAR(r.image.at(4, 4)[3], expected, 1e-6) << f;
    EXPECT_NEAR(r.image.at(4, 4)[0], expected, 1e-6);  // red = 1: colour equals opacity
    EXPECT_NEAR(r.image.at(4, 4)[1], 0.5 * expected, 1e-6);
    EXPECT_EQ(r.samples, uint64_t(n) * 64);
  }
}

TEST(Reference, EarlyRayTerminationStopsAtThreshold) {
  const auto full = render_constant(0.5, 1.0, {16, 16, 16}, false);
  const auto ert = render_constant(0.5, 1.0, {16, 16, 16}, true);
  EXPECT_LT(ert.samples, full.samples);
  EXPECT_GE(ert.image.at(3, 3)[3], 0.99f);
  EXPECT_NEAR(ert.image.at(3, 3)[3], full.image.at(3, 3)[3], 0.01);
}

TEST(Reference, SamplingFactorsConverge) {
  SynthOptions o;
  o.dims = {48, 48, 48};
  const DenseVolume v = synth_volume(o);
  const auto tf = TransferFunction::ramp(40, 255);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  const auto lut = build_lut(tf, mapping, shader::kLutSize);
  RenderSettings s;
  s.width = s.height = 32;
  s.early_ray_termination = false;
  const Camera cam = default_view(v.info.extent());
  const ViewRays rays = make_view_rays(cam, v.info.spacing, s.width, s.height);
  s.sampling = 16;
  const auto ref = reference_render(v, lut, mapping, rays, s);
  double previous = 1e9;
  for (double f : {0.5, 2.0, 8.0}) {
    s.sampling = f;
    const auto img = reference_render(v, lut, mapping, rays, s);
    double max_err = 0;
    for (size_t i = 0; i < img.image.pixels.size(); ++i)
      max_err = std::fmax(max_err, std::fabs(img.image.pixels[i] - ref.image.pixels[i]));
    EXPECT_LT(max_err, previous) << f;
    previous = max_err;
  }
  EXPECT_LT(previous, 0.02);
}

TEST(Reference, MissingRaysAreBlack) {
  const DenseVolume v = constant_volume({4, 4, 4}, 200);
  TransferFunction tf;
  tf.points = {{0, {1, 1, 1, 1}}};
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  RenderSettings s;
  s.width = s.height = 4;
  Camera cam;
  cam.eye = {100, 100, -10};  // looks past the volume
  cam.at = {100, 100, 10};
  cam.fov_deg = 1;
  const auto r = reference_render(v, build_lut(tf, mapping, shader::kLutSize), mapping,
                                  make_view_rays(cam, v.info.spacing, 4, 4), s);
  EXPECT_EQ(r.samples, 0u);
  for (float p : r.image.pixels) EXPECT_EQ(p, 0.0f);
}
