// Occupied runs (kSpecOccupiedRuns, RendererOptions::occupied_runs): inside a cube of occupied
// blocks the ray caster takes its samples without a skip-map read per block entered. The promise
// is that of skipping: the same samples, the same bits. Each case renders with the runs on and off
// in every skipping mode (and --ess none), demands bit-identical float images and equal sample
// counts, and fewer map reads with the runs where the volume is dense.
#include <gtest/gtest.h>

#include <cstring>
#include <random>

#include "gpu_test_support.hpp"
#include "render/volume_renderer.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class OccupiedRuns : public GpuTest {};

struct Case {
  DenseVolume volume;
  TransferFunction tf;
  ViewRays rays;
  RenderSettings settings;
  unsigned block = 1;
};

// Returns the map reads saved by the runs (off minus on) in Chebyshev mode.
int64_t expect_same_with_and_without_runs(const Case& c, const std::string& name) {
  const auto [lo, hi] = value_range(c.volume);
  const auto mapping = make_value_mapping(c.volume.info.type, lo, hi, shader::kLutSize);
  const auto lut = build_lut(c.tf, mapping, shader::kLutSize);
  VolumeRenderer with(shared_context()), without(shared_context());
  RendererOptions off;
  off.occupied_runs = false;
  without.set_options(off);
  for (VolumeRenderer* r : {&with, &without}) {
    r->upload_volume(c.volume, mapping, c.block);
    r->set_lut(lut);
  }
  RenderSettings s = c.settings;
  s.ess = EssMode::None;
  const ImageRGBA none = without.render(c.rays, s);
  const size_t bytes = none.pixels.size() * sizeof(float);
  int64_t saved = 0;
  for (const EssMode mode : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
    s.ess = mode;
    const ImageRGBA a = with.render(c.rays, s), b = without.render(c.rays, s);
    EXPECT_EQ(std::memcmp(a.pixels.data(), b.pixels.data(), bytes), 0)
        << name << ": the runs changed the " << ess_mode_name(mode) << " image (max 8-bit diff " << max_diff_8bit(a, b) << ")";
    EXPECT_EQ(std::memcmp(a.pixels.data(), none.pixels.data(), bytes), 0) << name << ": " << ess_mode_name(mode) << " against none";
    const FrameCounters ca = with.count(c.rays, s), cb = without.count(c.rays, s);
    EXPECT_EQ(ca.volume_samples, cb.volume_samples) << name << " " << ess_mode_name(mode);
    EXPECT_EQ(ca.skipped_samples, cb.skipped_samples) << name << " " << ess_mode_name(mode);
    if (mode == EssMode::Chebyshev) saved = int64_t(cb.map_samples) - int64_t(ca.map_samples);
  }
  return saved;
}

}  // namespace

// Random volumes, tables, block sizes and cameras (inside and outside, axis and oblique views).
TEST_F(OccupiedRuns, SameBitsAndSamplesOnRandomVolumes) {
  std::mt19937_64 rng(3131);
  auto uniform = [&](double a, double b) { return a + (b - a) * (double(rng() >> 11) * 0x1.0p-53); };
  const SynthShape shapes[] = {SynthShape::Blobs, SynthShape::Noise, SynthShape::Shells};
  const VoxelType types[] = {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Float32};
  const unsigned blocks[] = {1, 2, 4, 1, 8};
  for (int trial = 0; trial < 8; ++trial) {
    Case c;
    const Dims dims{uint32_t(uniform(20, 60)), uint32_t(uniform(20, 60)), uint32_t(uniform(20, 60))};
    c.volume = synth(shapes[trial % 3], dims, types[trial % 3], uniform(0.1, 0.5), 700 + trial);
    const auto [lo, hi] = value_range(c.volume);
    const double a = uniform(0.0, 0.4), b = uniform(a + 0.05, 1.0);
    c.tf = TransferFunction::ramp(lo + a * (hi - lo), lo + b * (hi - lo));
    c.block = blocks[trial % 5];
    c.settings = settings(40, 36, uniform(0.5, 3.0), trial % 2 == 0);
    const Vec3 extent = c.volume.info.extent(), centre = extent * 0.5;
    const Vec3 dir = normalize(Vec3{uniform(-1, 1), uniform(-1, 1), uniform(-1, 1)});
    if (trial % 4 == 3) {
      c.rays = make_view_rays(axis_view(trial % 2 ? "-y" : "+x", extent, 40, 36), {1, 1, 1}, 40, 36);
    } else {
      const double distance = trial % 4 == 1 ? 0.2 * length(extent) : 2.5 * length(extent);
      c.rays = perspective(centre + dir * distance, centre, {0, 0, 1}, 50, 40, 36);
    }
    expect_same_with_and_without_runs(c, "random_" + std::to_string(trial));
  }
}

// A dense volume (every block occupied, the semi-transparent case of issue 31): the runs must
// save map reads (else the variant is not exercised and this test is weak), and still agree.
TEST_F(OccupiedRuns, DenseVolumeReadsTheMapLess) {
  Case c;
  c.volume = synth(SynthShape::Noise, {48, 40, 36}, VoxelType::UInt8);
  TransferFunction tf;
  tf.points = {{0, {1, 1, 1, 0.01}}, {255, {0.5, 0.8, 1, 0.05}}};
  c.tf = tf;
  c.settings = settings(48, 48, 2.0, true);
  c.rays = perspective({-40, -30, -60}, {24, 20, 18}, {0, 0, 1}, 35, 48, 48);
  for (const unsigned block : {1u, 4u}) {
    c.block = block;
    const int64_t saved = expect_same_with_and_without_runs(c, "dense_B" + std::to_string(block));
    EXPECT_GT(saved, 0) << "B = " << block << ": the runs read the map as often as the blocks do";
  }
  // A camera inside the dense volume, and a view along an axis through block faces.
  c.block = 1;
  c.rays = perspective({20.5, 17, 15}, {48, 40, 30}, {0, 0, 1}, 80, 48, 48);
  EXPECT_GT(expect_same_with_and_without_runs(c, "dense_inside"), 0);
  c.rays = make_view_rays(axis_view("+z", c.volume.info.extent(), 48, 48), {1, 1, 1}, 48, 48);
  EXPECT_GT(expect_same_with_and_without_runs(c, "dense_axis"), 0);
}
