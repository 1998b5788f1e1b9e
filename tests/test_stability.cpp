// Stability (issue 6): hard inputs that must neither crash nor produce NaN pixels, each with a
// defined result that is checked: the GPU image equals the CPU oracle (2/255) and skipping
// keeps it bit-identical. Non-finite voxels, extreme value ranges, negative int16 data,
// degenerate transfer functions, opacity 1 everywhere, sampling factors 0.01 and 64, images of
// 1 x 1 and 4096 x 4096.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <random>

#include "convert/brick_converter.hpp"
#include "maps/residency.hpp"
#include "gpu_test_support.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"
#include "stream/sparse_volume.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

struct Case {
  DenseVolume volume;
  TransferFunction tf;
  RenderSettings settings;
  double lo = 0, hi = 0;  // table range; the finite data range when equal
  Camera camera;
  bool has_camera = false;
};

struct Outcome {
  ImageRGBA gpu, cpu;
  int max_diff_8bit = 0;
  size_t nan_pixels = 0;
  FrameCounters counters;  // Chebyshev variant
};

size_t count_nan(const ImageRGBA& image) {
  size_t n = 0;
  for (float p : image.pixels) n += !std::isfinite(p);
  return n;
}

// GPU with none / block / Chebyshev (bit-identical demanded) and the oracle on the volume after
// the documented non-finite rule.
Outcome run_case(Case c, const std::string& name) {
  if (c.lo == c.hi) std::tie(c.lo, c.hi) = value_range(c.volume);
  const auto mapping = make_value_mapping(c.volume.info.type, c.lo, c.hi, shader::kLutSize);
  const auto lut = build_lut(c.tf, mapping, shader::kLutSize);
  const Camera camera = c.has_camera ? c.camera : default_view(c.volume.info.extent());
  const ViewRays rays = make_view_rays(camera, c.volume.info.spacing, c.settings.width, c.settings.height);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(c.volume, mapping);  // applies the non-finite rule itself
  renderer.set_lut(lut);
  Outcome out;
  for (EssMode ess : {EssMode::None, EssMode::Block, EssMode::Chebyshev}) {
    RenderSettings s = c.settings;
    s.ess = ess;
    const ImageRGBA image = renderer.render(rays, s);
    if (ess == EssMode::None) {
      out.gpu = image;
    } else {
      EXPECT_EQ(std::memcmp(image.pixels.data(), out.gpu.pixels.data(), image.pixels.size() * sizeof(float)), 0)
          << name << ": skipping changed the image (" << ess_mode_name(ess) << ")";
      out.counters = renderer.count(rays, s);
    }
  }
  DenseVolume clean = c.volume;
  replace_non_finite(clean);
  out.cpu = reference_render(clean, lut, mapping, rays, c.settings).image;
  out.max_diff_8bit = max_diff_8bit(out.gpu, out.cpu);
  out.nan_pixels = count_nan(out.gpu);
  std::printf("[ stable ] %-30s max |gpu - cpu| %d/255, NaN pixels %zu\n", name.c_str(), out.max_diff_8bit, out.nan_pixels);
  EXPECT_EQ(out.nan_pixels, 0u) << name;
  EXPECT_EQ(count_nan(out.cpu), 0u) << name;
  EXPECT_LE(out.max_diff_8bit, 2) << name;
  return out;
}

double image_sum(const ImageRGBA& image) {
  double sum = 0;
  for (float p : image.pixels) sum += p;
  return sum;
}

void set_float(DenseVolume& v, size_t index, float value) { std::memcpy(&v.data[index * 4], &value, 4); }

class Stability : public GpuTest {};

}  // namespace

// Rule (docs/usage.md): NaN and -Inf become the smallest finite value, +Inf the largest, in the
// converter's summaries and in every upload. Clusters of them, also where gradients are taken.
TEST_F(Stability, NaNAndInfVoxelsFollowTheRuleAndNeverMakeNaNPixels) {
  DenseVolume v = synth(SynthShape::Noise, {30, 26, 22}, VoxelType::Float32);
  std::mt19937 rng(9);
  for (int k = 0; k < 400; ++k) {
    const size_t i = rng() % v.info.voxel_count();
    set_float(v, i, k % 3 == 0 ? NAN : (k % 3 == 1 ? INFINITY : -INFINITY));
  }
  for (size_t i = 5000; i < 5400; ++i) set_float(v, i, NAN);  // a whole run of NaN
  Case c{v, colourful(0.2, 0.9)};
  c.settings = settings(48, 40, 1.0, false);
  const Outcome plain = run_case(c, "nan_inf");
  EXPECT_GT(image_sum(plain.gpu), 1.0);
  c.settings.effects.shading = c.settings.effects.gradient_opacity = true;
  c.settings.effects.gradient_points = {{0, 0.2}, {2, 1}};
  run_case(c, "nan_inf_shaded");

  // The brick file applies the same rule: sparse frames equal the dense ones, bit for bit.
  if (!shared_context().has_sparse()) GTEST_SKIP() << "the Vulkan device has no sparse 3D residency";
  TempDir dir;
  const std::string raw = dir.file("nan_30x26x22_float32.raw");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, dir.file("nan.scv"), {});
  const ScvReader reader(dir.file("nan.scv"));
  const auto [lo, hi] = value_range(v);
  EXPECT_EQ(reader.header().value_min, lo);
  EXPECT_EQ(reader.header().value_max, hi);
  const auto mapping = make_value_mapping(VoxelType::Float32, lo, hi, shader::kLutSize);
  const auto lut = build_lut(colourful(0.2, 0.9), mapping, shader::kLutSize);
  VolumeRenderer sparse(shared_context()), dense(shared_context());
  SparseVolume(sparse, reader).upload(0, mapping, 4, std::vector<uint8_t>(make_brick_grid(v.info.dims, reader.header().brick).brick_count(), 1));
  sparse.set_lut(lut);
  dense.upload_volume(v, mapping);
  dense.set_lut(lut);
  RenderSettings s = settings(48, 40);
  s.ess = EssMode::Chebyshev;
  const ViewRays rays = make_view_rays(default_view(v.info.extent()), v.info.spacing, 48, 40);
  const ImageRGBA a = sparse.render(rays, s), b = dense.render(rays, s);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_EQ(count_nan(a), 0u);
}

// Float data spanning 1e-30 .. 1e30 (log-uniform): the table over the whole range, and over a
// range a billionth of it, where most values lie far beyond the table (float overflow of
// value * scale to +Inf clamps to the last entry, as the oracle's double clamps).
TEST_F(Stability, FloatDataSpanning1e30To1e30) {
  DenseVolume v = synth(SynthShape::Noise, {28, 24, 20}, VoxelType::Float32);
  float* f = reinterpret_cast<float*>(v.data.data());
  const auto [n0, n1] = value_range(v);
  for (size_t i = 0; i < v.info.voxel_count(); ++i)
    f[i] = float(std::pow(10.0, -30.0 + 60.0 * (f[i] - n0) / (n1 - n0)));
  const auto [lo, hi] = value_range(v);
  ASSERT_LT(lo, 1e-25);
  ASSERT_GT(hi, 1e25);
  Case wide{v, colourful(0, hi)};
  wide.settings = settings(40, 36);
  run_case(wide, "range_1e-30_1e30");
  // Shaded: gradients up to ~1e30 per voxel, whose squares overflow float; the normal and the
  // magnitude are taken after scaling by the largest component, as the oracle's double gets them.
  wide.settings.effects.shading = wide.settings.effects.gradient_opacity = true;
  wide.settings.effects.gradient_points = {{0, 0.2}, {1e29, 1}};
  run_case(wide, "range_1e-30_1e30_shaded");
  Case narrow{v, colourful(0, 1e-21)};
  narrow.lo = 0;
  narrow.hi = 1e-21;
  narrow.settings = settings(40, 36);
  const Outcome o = run_case(narrow, "range_narrow_1e-21");
  EXPECT_GT(image_sum(o.gpu), 1.0);
}

TEST_F(Stability, Int16NegativeValuesWithEveryEffect) {
  DenseVolume v = synth(SynthShape::Shells, {34, 30, 26}, VoxelType::Int16);
  int16_t* p = reinterpret_cast<int16_t*>(v.data.data());
  for (size_t i = 0; i < v.info.voxel_count(); ++i) p[i] = int16_t(-30000 + int(p[i]) / 2);  // all negative
  const auto [lo, hi] = value_range(v);
  ASSERT_LT(hi, 0);
  Case c{v, colourful(lo, hi)};
  c.settings = settings(44, 40);
  c.settings.effects.shading = c.settings.effects.jitter = c.settings.effects.gradient_opacity = true;
  c.settings.effects.gradient_points = {{0, 0.3}, {500, 1}};
  EXPECT_GT(image_sum(run_case(c, "int16_negative_effects").gpu), 1.0);
}

TEST_F(Stability, SingleControlPointAndDuplicatePositions) {
  const DenseVolume v = synth(SynthShape::Blobs, {32, 28, 24}, VoxelType::UInt8, 0.2);
  // One point: the function is that constant everywhere. Opaque: every block is occupied.
  Case one{v, {}};
  one.tf.points = {{100, {0.9, 0.5, 0.2, 0.05}}};
  one.settings = settings(40, 36);
  const Outcome o = run_case(one, "single_point");
  EXPECT_EQ(o.counters.skipped_samples, 0u) << "a constant visible function leaves nothing to skip";
  // One transparent point: nothing is visible, the image is black and no volume sample is taken.
  Case none{v, {}};
  none.tf.points = {{100, {1, 1, 1, 0}}};
  none.settings = settings(40, 36);
  const Outcome n = run_case(none, "single_transparent_point");
  EXPECT_EQ(image_sum(n.gpu), 0.0);
  EXPECT_EQ(n.counters.volume_samples, 0u);
  // Duplicate positions make a step (right-continuous), even three at one value.
  Case step{v, {}};
  step.tf.points = {{0, {0, 0, 1, 0}}, {120, {0, 0, 1, 0}}, {120, {1, 0, 0, 0.4}}, {120, {1, 1, 0, 0.6}}, {255, {1, 1, 1, 0.9}}};
  step.settings = settings(40, 36);
  EXPECT_GT(image_sum(run_case(step, "duplicate_positions").gpu), 1.0);
}

// Opacity 1 at every sample: alpha' = 1 - 1e-7^step (the base is kept >= 1e-7, so pow never
// sees 0): the first sample decides the pixel, ERT stops after it, and no NaN appears.
TEST_F(Stability, OpacityOneAtEverySample) {
  const DenseVolume v = synth(SynthShape::Noise, {24, 24, 24}, VoxelType::UInt8);
  Case c{v, {}};
  c.tf.points = {{0, {0.2, 0.6, 1.0, 1.0}}};
  c.lo = 0;
  c.hi = 255;
  c.settings = settings(32, 32);
  const Outcome o = run_case(c, "opacity_one");
  // Every sample has the same colour, so a pixel is that colour times its opacity; rays through
  // a long segment stop at their first sample with opacity 1 - 1e-7^step; short corner
  // segments (step << 1 voxel) may take a second.
  size_t hit = 0, opaque = 0;
  for (size_t p = 0; p < o.gpu.pixels.size() / 4; ++p) {
    const float* px = &o.gpu.pixels[4 * p];
    if (px[3] == 0) continue;
    ++hit;
    opaque += px[3] >= 0.99f;
    EXPECT_LE(px[3], 1.0f);
    EXPECT_NEAR(px[0], 0.2 * px[3], 1e-6);
    EXPECT_NEAR(px[1], 0.6 * px[3], 1e-6);
    EXPECT_NEAR(px[2], 1.0 * px[3], 1e-6);
  }
  EXPECT_GT(hit, 100u);
  EXPECT_GT(opaque, hit * 9 / 10);
  EXPECT_GE(o.counters.volume_samples, hit);
  EXPECT_LE(o.counters.volume_samples, hit + (hit - opaque) + hit / 10) << "about one sample per hit ray";
  c.settings.early_ray_termination = false;
  run_case(c, "opacity_one_no_ert");
}

TEST_F(Stability, SamplingFactors0p01And64) {
  const DenseVolume v = synth(SynthShape::Shells, {40, 36, 32}, VoxelType::UInt16);
  for (double f : {0.01, 64.0}) {
    Case c{v, colourful(0, 65535)};
    c.settings = settings(f > 1 ? 24 : 48, f > 1 ? 20 : 40, f, false);
    const Outcome o = run_case(c, "sampling_" + std::to_string(f));
    if (f < 1) {
      // n = ceil(max(d) |dt| f) >= 1: one sample stands for a whole segment, corrected for its length.
      EXPECT_GT(image_sum(o.gpu), 0.1);
    }
  }
}

TEST_F(Stability, ImagesOf1x1And4096x4096) {
  const DenseVolume v = synth(SynthShape::Blobs, {12, 12, 12}, VoxelType::UInt8, 0.4);
  Case one{v, colourful(0, 255)};
  one.settings = settings(1, 1);
  one.has_camera = true;
  one.camera = axis_view("+z", v.info.extent(), 1, 1);
  EXPECT_GT(image_sum(run_case(one, "image_1x1").gpu), 0.0) << "the single ray through the centre hits the blobs";

  const unsigned n = 4096;
  const auto [lo, hi] = value_range(v);
  const auto mapping = make_value_mapping(VoxelType::UInt8, lo, hi, shader::kLutSize);
  const auto lut = build_lut(colourful(0, 255), mapping, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping);
  renderer.set_lut(lut);
  RenderSettings s = settings(n, n);
  s.ess = EssMode::Chebyshev;
  const ViewRays rays = make_view_rays(default_view(v.info.extent()), v.info.spacing, n, n);
  const ImageRGBA image = renderer.render(rays, s);
  ASSERT_EQ(image.pixels.size(), size_t(n) * n * 4);
  EXPECT_EQ(count_nan(image), 0u);
  // The oracle for a sample of pixels (the whole image would take minutes on the CPU); the
  // corners and the centre among them.
  std::mt19937 rng(4096);
  std::vector<std::pair<unsigned, unsigned>> pixels = {{0, 0}, {n - 1, 0}, {0, n - 1}, {n - 1, n - 1}, {n / 2, n / 2}};
  for (int k = 0; k < 300; ++k) pixels.push_back({rng() % n, rng() % n});
  int worst = 0, visible = 0;
  for (auto [x, y] : pixels) {
    const auto ref = reference_pixel(v, lut, mapping, rays, s, x, y);
    const float* px = image.at(x, y);
    visible += px[3] > 0;
    for (int ch = 0; ch < 3; ++ch)
      worst = std::max(worst, std::abs(int(quantize_channel(px[ch])) - int(quantize_channel(float(ref[ch])))));
  }
  std::printf("[ stable ] image_4096x4096: %d of %zu checked pixels visible, max |gpu - cpu| %d/255\n", visible,
              pixels.size(), worst);
  EXPECT_LE(worst, 2);
  EXPECT_GT(visible, 30);
}
