// GPU ray caster against the double-precision CPU oracle. Tolerance: max 2/255 per channel of
// the 8-bit image (and the measured maximum is printed). On failure the GPU image, the oracle
// image and a diff (x16) are written to test_output/ beside the test binary's working directory.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>

#include "core/synth.hpp"
#include "gpu/compute_pipeline.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"
#include "gpu_test_support.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

struct Case {
  DenseVolume volume;
  TransferFunction tf;
  Camera camera;
  RenderSettings settings;
  double lo = 0, hi = 0;  // value range; computed when lo == hi
};

struct Comparison {
  int max_diff_8bit = 0;
  double max_diff = 0;
  uint64_t gpu_samples = 0, cpu_samples = 0;
  ImageRGBA gpu, cpu;
};

void write_failure_images(const std::string& name, const Comparison& c) {
  std::filesystem::create_directories("test_output");
  write_png(c.gpu, "test_output/" + name + "_gpu.png");
  write_png(c.cpu, "test_output/" + name + "_oracle.png");
  ImageRGBA diff(c.gpu.width, c.gpu.height);
  for (size_t i = 0; i < diff.pixels.size(); ++i)
    diff.pixels[i] = 16.0f * std::fabs(c.gpu.pixels[i] - c.cpu.pixels[i]);
  write_png(diff, "test_output/" + name + "_diff.png");
}

Comparison compare(Case& c) {
  VolumeRenderer renderer(shared_context());
  if (c.lo == c.hi) std::tie(c.lo, c.hi) = value_range(c.volume);
  const auto mapping = make_value_mapping(c.volume.info.type, c.lo, c.hi, shader::kLutSize);
  const auto lut = build_lut(c.tf, mapping, shader::kLutSize);
  const auto rays = make_view_rays(c.camera, c.volume.info.spacing, c.settings.width, c.settings.height);
  renderer.upload_volume(c.volume, mapping);
  renderer.set_lut(lut);
  Comparison out;
  out.gpu = renderer.render(rays, c.settings);
  out.gpu_samples = renderer.count(rays, c.settings).volume_samples;
  auto ref = reference_render(c.volume, lut, mapping, rays, c.settings);
  out.cpu = std::move(ref.image);
  out.cpu_samples = ref.samples;
  for (size_t i = 0; i < out.gpu.pixels.size(); ++i) {
    if ((i & 3) == 3) continue;  // alpha is not in the PNG
    out.max_diff = std::fmax(out.max_diff, std::fabs(out.gpu.pixels[i] - out.cpu.pixels[i]));
    out.max_diff_8bit = std::max(out.max_diff_8bit, std::abs(int(quantize_channel(out.gpu.pixels[i])) -
                                                             int(quantize_channel(out.cpu.pixels[i]))));
  }
  return out;
}

void expect_matches_oracle(Case c, const std::string& name) {
  const Comparison r = compare(c);
  std::printf("[ oracle ] %-28s max |gpu - cpu| = %.5f (%d/255), samples gpu %llu cpu %llu\n",
              name.c_str(), r.max_diff, r.max_diff_8bit, (unsigned long long)r.gpu_samples,
              (unsigned long long)r.cpu_samples);
  ::testing::Test::RecordProperty("max_diff_8bit", r.max_diff_8bit);
  EXPECT_LE(r.max_diff_8bit, 2) << name;
  // Eqn 2's ceil can differ between float and double on a ray whose sample count sits on an
  // integer; such rays are rare, so the totals agree to well within 0.5 %.
  EXPECT_NEAR(double(r.gpu_samples), double(r.cpu_samples), 0.005 * double(r.cpu_samples) + 2);
  EXPECT_GT(r.cpu_samples, 0u);
  if (::testing::Test::HasFailure()) write_failure_images(name, r);
}

class GpuOracle : public GpuTest {};

}  // namespace

TEST_F(GpuOracle, ShellsPerspectiveRamp) {
  Case c{synth(SynthShape::Shells, {64, 64, 64}, VoxelType::UInt8), TransferFunction::ramp(60, 255)};
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(96, 80);
  expect_matches_oracle(std::move(c), "shells_perspective");
}

TEST_F(GpuOracle, BlobsUInt16AxisParallelRaysErtOff) {
  for (const char* axis : {"+z", "-x", "+y"}) {
    Case c{synth(SynthShape::Blobs, {48, 40, 36}, VoxelType::UInt16, 0.15), colourful(0, 65535)};
    c.camera = axis_view(axis, c.volume.info.extent(), 64, 64);
    c.settings = settings(64, 64, 1.0, false);
    expect_matches_oracle(std::move(c), std::string("blobs_axis_") + (axis[0] == '+' ? "p" : "m") + axis[1]);
  }
}

TEST_F(GpuOracle, NoiseFloat32OddDimsSamplingFactors) {
  for (double f : {0.5, 2.5}) {
    Case c{synth(SynthShape::Noise, {37, 29, 23}, VoxelType::Float32), colourful(0.2, 0.9)};
    c.camera = default_view(c.volume.info.extent());
    c.settings = settings(72, 56, f, true);
    expect_matches_oracle(std::move(c), "noise_float_f" + std::to_string(int(f * 10)));
  }
}

TEST_F(GpuOracle, Int16NegativeValues) {
  Case c{synth(SynthShape::Shells, {40, 40, 40}, VoxelType::Int16), colourful(-1000, 3000)};
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(64, 64);
  expect_matches_oracle(std::move(c), "int16_negative");
}

TEST_F(GpuOracle, CameraInsideTheVolume) {
  Case c{synth(SynthShape::Blobs, {48, 48, 48}, VoxelType::UInt8, 0.2), colourful(0, 255)};
  c.camera.eye = {24, 20, 22};
  c.camera.at = {40, 30, 45};
  c.camera.up = {0, 1, 0};
  c.camera.fov_deg = 70;
  c.settings = settings(64, 64, 1.0, false);
  expect_matches_oracle(std::move(c), "camera_inside");
}

TEST_F(GpuOracle, RaysOnTheBoxFacesAndEdges) {
  // Ortho height twice the extent: pixel centres fall exactly on x = 0, y = 0 and the far faces.
  Case c{synth(SynthShape::Noise, {8, 8, 8}, VoxelType::UInt8), TransferFunction::ramp(0, 255)};
  c.camera = axis_view("+z", c.volume.info.extent(), 32, 32);
  c.camera.ortho_height = 16;
  c.settings = settings(32, 32, 1.0, false);
  expect_matches_oracle(std::move(c), "box_faces");
}

TEST_F(GpuOracle, SingleVoxelVolumeAndAnisotropicSpacing) {
  Case c{synth(SynthShape::Noise, {1, 1, 1}, VoxelType::UInt8), TransferFunction::ramp(0, 10)};
  c.lo = 0;
  c.hi = 255;
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(16, 16, 1.0, false);
  expect_matches_oracle(std::move(c), "single_voxel");
  Case d{synth(SynthShape::Shells, {32, 32, 16}, VoxelType::UInt8), TransferFunction::ramp(60, 255)};
  d.volume.info.spacing = {1, 1, 2};
  d.camera = default_view(d.volume.info.extent());
  d.settings = settings(48, 48);
  expect_matches_oracle(std::move(d), "anisotropic_spacing");
}

TEST_F(GpuOracle, DeterministicBits) {
  Case c{synth(SynthShape::Blobs, {40, 40, 40}, VoxelType::UInt8, 0.3), colourful(0, 255)};
  const auto [lo, hi] = value_range(c.volume);
  const auto mapping = make_value_mapping(VoxelType::UInt8, lo, hi, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(c.volume, mapping);
  renderer.set_lut(build_lut(c.tf, mapping, shader::kLutSize));
  const auto s = settings(64, 48);
  const auto rays = make_view_rays(default_view(c.volume.info.extent()), {1, 1, 1}, 64, 48);
  const ImageRGBA a = renderer.render(rays, s);
  const ImageRGBA b = renderer.render(rays, s);
  ASSERT_EQ(a.pixels.size(), b.pixels.size());
  EXPECT_EQ(std::memcmp(a.pixels.data(), b.pixels.data(), a.pixels.size() * sizeof(float)), 0);
  double sum = 0;
  for (float p : a.pixels) sum += p;
  EXPECT_GT(sum, 1.0) << "image is empty: the test would prove nothing";
}

TEST_F(GpuOracle, TimingReturnsOneDurationPerFrame) {
  Case c{synth(SynthShape::Shells, {32, 32, 32}, VoxelType::UInt8), TransferFunction::ramp(60, 255)};
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(c.volume, mapping);
  renderer.set_lut(build_lut(c.tf, mapping, shader::kLutSize));
  const auto rays = make_view_rays(default_view(c.volume.info.extent()), {1, 1, 1}, 32, 32);
  const auto ms = renderer.time_frames(rays, settings(32, 32), 3);
  ASSERT_EQ(ms.size(), 3u);
  for (double t : ms) EXPECT_GT(t, 0.0);
}

// --- Effects (issue 6): each effect against the oracle's double-precision twin. ---

namespace {
Effects shaded_with_two_lights() {
  Effects e;
  e.shading = true;
  Light key;
  key.headlight = false;
  key.direction = {0.3, -0.5, -0.8};
  key.colour = {1.0, 0.9, 0.8};
  e.lights = {Light{}, key};
  return e;
}

double mean_abs_difference(const ImageRGBA& a, const ImageRGBA& b) {
  double sum = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) sum += std::fabs(a.pixels[i] - b.pixels[i]);
  return sum / double(a.pixels.size());
}
}  // namespace

TEST_F(GpuOracle, ShadingMatchesTheOracleAndChangesTheImage) {
  for (VoxelType type : {VoxelType::UInt8, VoxelType::Float32}) {
    Case c{synth(SynthShape::Shells, {48, 44, 40}, type), TransferFunction::ramp(0, 1)};
    const auto [lo, hi] = value_range(c.volume);
    c.tf = colourful(lo, hi);
    c.camera = default_view(c.volume.info.extent());
    c.settings = settings(80, 64);
    Case flat = c;
    c.settings.effects = shaded_with_two_lights();
    const Comparison shaded = compare(c), unshaded = compare(flat);
    // The effect must do something visible, or matching the oracle would prove nothing.
    EXPECT_GT(mean_abs_difference(shaded.gpu, unshaded.gpu), 0.003);
    expect_matches_oracle(std::move(c), "shading_" + std::string(voxel_type_name(type)));
  }
}

TEST_F(GpuOracle, GradientOpacityMatchesTheOracle) {
  Case c{synth(SynthShape::Blobs, {44, 40, 36}, VoxelType::UInt16, 0.2), colourful(0, 65535)};
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(72, 64, 1.0, false);
  c.volume.info.spacing = {1.0, 1.5, 0.75};  // gradients are per world unit
  c.camera = default_view(c.volume.info.extent());
  // Opacity only where the data change fast: boundaries of the blobs.
  c.settings.effects.gradient_opacity = true;
  c.settings.effects.gradient_points = {{0.0, 0.0}, {60000.0, 1.0}};
  Case flat = c;
  flat.settings.effects = {};
  EXPECT_GT(mean_abs_difference(compare(c).gpu, compare(flat).gpu), 0.01);
  expect_matches_oracle(std::move(c), "gradient_opacity");
}

TEST_F(GpuOracle, JitterMatchesTheOracleAndTakesOneSampleLessPerRay) {
  Case c{synth(SynthShape::Noise, {33, 29, 31}, VoxelType::Float32), colourful(0.2, 0.9)};
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(64, 56, 0.7, false);
  c.settings.effects.jitter = true;
  c.settings.effects.jitter_seed = 7;
  Case flat = c;
  flat.settings.effects = {};
  const Comparison jittered = compare(c), plain = compare(flat);
  EXPECT_GT(mean_abs_difference(jittered.gpu, plain.gpu), 1e-4);
  // Every hit ray with n >= 2 samples takes n - 1.
  EXPECT_LT(jittered.cpu_samples, plain.cpu_samples);
  EXPECT_GT(jittered.cpu_samples, plain.cpu_samples * 9 / 10);
  expect_matches_oracle(std::move(c), "jitter");
}

TEST_F(GpuOracle, AllEffectsTogetherWithAnisotropicSpacing) {
  Case c{synth(SynthShape::Shells, {40, 40, 24}, VoxelType::Int16), colourful(-1000, 3000)};
  c.volume.info.spacing = {1, 1, 2};
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(64, 64);
  c.settings.effects = shaded_with_two_lights();
  c.settings.effects.gradient_opacity = true;
  c.settings.effects.gradient_points = {{0.0, 0.2}, {100.0, 1.0}};
  c.settings.effects.jitter = true;
  expect_matches_oracle(std::move(c), "all_effects");
}

// A scene without effects runs a variant from which the effects' code was removed by
// specialisation; it must render the very bits of the ray caster compiled without that code.
TEST_F(GpuOracle, EffectsNotAskedForChangeNoBitAgainstTheBuildWithoutThem) {
  const DenseVolume v = synth(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt8, 0.2);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping);
  renderer.set_lut(build_lut(colourful(0, 255), mapping, shader::kLutSize));
  const auto rays = make_view_rays(default_view(v.info.extent()), {1, 1, 1}, 64, 48);
  for (EssMode ess : {EssMode::None, EssMode::Chebyshev}) {
    RenderSettings s = settings(64, 48);
    s.ess = ess;
    const ImageRGBA with_code = renderer.render(rays, s);
    renderer.set_options({.without_effect_code = true});
    const ImageRGBA without_code = renderer.render(rays, s);
    renderer.set_options({});
    EXPECT_EQ(std::memcmp(with_code.pixels.data(), without_code.pixels.data(), with_code.pixels.size() * sizeof(float)), 0);
    s.effects.shading = true;  // and the shaded variant is a different image
    EXPECT_GT(mean_abs_difference(renderer.render(rays, s), without_code), 0.005);
  }
}

// The 2D transfer function: colour and opacity from the value and the gradient magnitude, rows
// mixed linearly; the 1D table (the rows' envelope) gates visibility.
TEST_F(GpuOracle, Transfer2DMatchesTheOracleAndDependsOnTheGradient) {
  Case c{synth(SynthShape::Shells, {48, 44, 40}, VoxelType::UInt8), TransferFunction::ramp(0, 1)};
  Effects e;
  e.transfer_2d = true;
  TransferFunction flat, edge, steep;
  flat.points = {{60, {0, 0, 1, 0}}, {120, {0, 0.4, 1, 0.02}}, {255, {0, 0.6, 1, 0.05}}};
  edge.points = {{60, {1, 0.5, 0, 0}}, {120, {1, 0.6, 0.1, 0.5}}, {255, {1, 0.8, 0.3, 0.9}}};
  steep.points = {{60, {1, 1, 1, 0.2}}, {255, {1, 1, 1, 1}}};
  e.transfer_2d_rows = {flat, edge, steep};
  e.transfer_2d_gradients = {0, 20, 60};
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  c.lo = 0;
  c.hi = 255;
  c.tf = {};  // gate: the envelope, as the app sets it
  const std::vector<float> envelope =
      transfer_2d_envelope(build_transfer_2d_lut(e, mapping, shader::kLutSize), 3, shader::kLutSize);
  for (unsigned k = 0; k < shader::kLutSize; k += 512) EXPECT_GE(envelope[4 * k + 3], 0.0f);
  // The envelope as a transfer function: its table entries are what build_lut gives back.
  for (unsigned k = 0; k < shader::kLutSize; ++k) {
    if (k % 64) continue;
    const double value = 255.0 * k / (shader::kLutSize - 1);
    c.tf.points.push_back({value, {envelope[4 * k], envelope[4 * k + 1], envelope[4 * k + 2], envelope[4 * k + 3]}});
  }
  c.camera = default_view(c.volume.info.extent());
  c.settings = settings(80, 64);
  c.settings.effects = e;
  Case one_row = c;
  one_row.settings.effects.transfer_2d_rows = {edge};
  one_row.settings.effects.transfer_2d_gradients = {0};
  EXPECT_GT(mean_abs_difference(compare(c).gpu, compare(one_row).gpu), 0.003) << "the gradient axis must matter";
  expect_matches_oracle(one_row, "transfer_2d_one_row");
  expect_matches_oracle(std::move(c), "transfer_2d");
}

// Resources are given when commands are recorded (gpu::Bindings, push descriptors): a second
// volume, a new transfer function and a new output size create no pipeline, and the images are
// those of a renderer that never saw the first volume.
TEST_F(GpuOracle, NewVolumeOrTableCreatesNoPipeline) {
  const DenseVolume a = synth(SynthShape::Shells, {40, 36, 32}, VoxelType::UInt8);
  const DenseVolume b = synth(SynthShape::Blobs, {52, 30, 44}, VoxelType::UInt8, 0.2);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  const auto lut_a = build_lut(TransferFunction::ramp(60, 255), mapping, shader::kLutSize);
  const auto lut_b = build_lut(colourful(0, 255), mapping, shader::kLutSize);
  RenderSettings s = settings(48, 40);
  s.ess = EssMode::Chebyshev;
  const auto rays_a = make_view_rays(default_view(a.info.extent()), a.info.spacing, s.width, s.height);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(a, mapping);
  renderer.set_lut(lut_a);
  renderer.render(rays_a, s);
  const uint64_t created = gpu::ComputePipeline::created_count();

  renderer.upload_volume(b, mapping);
  renderer.set_lut(lut_b);
  RenderSettings bigger = s;
  bigger.width = 64;
  bigger.height = 50;
  const auto rays_b = make_view_rays(default_view(b.info.extent()), b.info.spacing, bigger.width, bigger.height);
  const ImageRGBA again = renderer.render(rays_b, bigger);
  renderer.set_lut(lut_a);
  const ImageRGBA again_a = renderer.render(rays_b, bigger);
  EXPECT_EQ(gpu::ComputePipeline::created_count(), created) << "a new volume, table or size built a pipeline";

  VolumeRenderer fresh(shared_context());
  fresh.upload_volume(b, mapping);
  fresh.set_lut(lut_b);
  EXPECT_EQ(fresh.render(rays_b, bigger).pixels, again.pixels);
  fresh.set_lut(lut_a);
  EXPECT_EQ(fresh.render(rays_b, bigger).pixels, again_a.pixels);
}
