// The blend modes (issue 28; BlendMode in core/render_settings.hpp): every mode matches the CPU
// oracle (max 1/255 per channel) and gives the same bits under every skipping mode, with cell
// skipping, with and without early ray termination (dense here; streamed from a brick file in
// test_sparse.cpp, Sparse.EveryBlendModeDrawsTheDenseVolumesBits).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/synth.hpp"
#include "gpu_test_support.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class Blend : public GpuTest {};

constexpr BlendMode kModes[] = {BlendMode::Mip, BlendMode::Average, BlendMode::Additive, BlendMode::MinIp};

struct Volume {
  DenseVolume volume;
  TransferFunction tf;
  ValueMapping mapping;
  std::vector<float> lut;
};

Volume make(SynthShape shape, const Dims& dims, VoxelType type, double occupancy, TransferFunction (*tf)(double, double)) {
  Volume v;
  v.volume = synth(shape, dims, type, occupancy);
  const auto [lo, hi] = value_range(v.volume);
  v.tf = tf(lo, hi);
  v.mapping = make_value_mapping(type, lo, hi, shader::kLutSize);
  v.lut = build_lut(v.tf, v.mapping, shader::kLutSize);
  return v;
}

TransferFunction upper_ramp(double lo, double hi) { return TransferFunction::ramp(lo + 0.55 * (hi - lo), hi); }

}  // namespace

TEST_F(Blend, EveryModeMatchesTheOracle) {
  const Volume cases[] = {make(SynthShape::Shells, {48, 40, 36}, VoxelType::UInt8, 0.1, upper_ramp),
                          make(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt16, 0.12, colourful)};
  for (const Volume& v : cases) {
    VolumeRenderer renderer(shared_context());
    renderer.upload_volume(v.volume, v.mapping);
    renderer.set_lut(v.lut);
    const Vec3 extent = v.volume.info.extent();
    const ViewRays rays = make_view_rays(default_view(extent), v.volume.info.spacing, 56, 48);
    for (const BlendMode mode : kModes)
      for (const bool ert : {true, false}) {
        RenderSettings s = settings(56, 48);
        s.blend = mode;
        s.early_ray_termination = ert;
        const ImageRGBA gpu = renderer.render(rays, s);
        const ImageRGBA cpu = reference_render(v.volume, v.lut, v.mapping, rays, s).image;
        const int d = max_diff_8bit(gpu, cpu);
        std::printf("[ oracle ] %-9s %-7s ERT %-3s max 8-bit difference %d\n", blend_mode_name(mode),
                    std::string(voxel_type_name(v.volume.info.type)).c_str(), ert ? "on" : "off", d);
        EXPECT_LE(d, 1) << blend_mode_name(mode) << " " << voxel_type_name(v.volume.info.type);
        // Not the composite picture: the mode took effect.
        RenderSettings c = s;
        c.blend = BlendMode::Composite;
        EXPECT_FALSE(same_bits(gpu, renderer.render(rays, c))) << blend_mode_name(mode);
      }
  }
}

TEST_F(Blend, SkippingNeverChangesABitInAnyMode) {
  const Volume v = make(SynthShape::Shells, {60, 50, 44}, VoxelType::UInt8, 0.08, upper_ramp);
  VolumeRenderer renderer(shared_context());
  renderer.set_options({.cell_skipping = true});
  renderer.upload_volume(v.volume, v.mapping, 4);
  renderer.set_lut(v.lut);
  const auto views = skipping_views(v.volume.info, 64, 56);
  for (const ViewRays& rays : views)
    for (const BlendMode mode : kModes)
      for (const bool ert : {true, false}) {
        RenderSettings s = settings(64, 56);
        s.blend = mode;
        s.early_ray_termination = ert;
        s.ess = EssMode::None;
        // MinIp skips where the table is opaque: its table is the ramp's opacity inverted, so
        // that the background is opaque and the shells' upper values clear.
        std::vector<float> lut = v.lut;
        if (mode == BlendMode::MinIp)
          for (size_t k = 0; k < shader::kLutSize; ++k) lut[4 * k + 3] = 1.0f - lut[4 * k + 3];
        renderer.set_lut(lut);
        const ImageRGBA none = renderer.render(rays, s);
        const uint64_t all = renderer.count(rays, s).volume_samples;
        for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic})
          for (const CellSkipping cells : {CellSkipping::Off, CellSkipping::On}) {
            s.ess = ess;
            s.cells = cells;
            const ImageRGBA skipped = renderer.render(rays, s);
            EXPECT_TRUE(same_bits(none, skipped))
                << blend_mode_name(mode) << " with " << ess_mode_name(ess) << (cells == CellSkipping::On ? " + cells" : "")
                << " changed the image (max 8-bit difference " << max_diff_8bit(none, skipped) << ")";
            EXPECT_LT(renderer.count(rays, s).volume_samples, all) << "skipping took every sample";
          }
      }
}

// Iso (BlendMode::Iso): the shaded surface where the data first reaches the value. The oracle
// takes the same decisions in double; a sample or midpoint within rounding of the value may fall
// on the other side there (a threshold, not a sum), so a few pixels may differ: at most 0.5 %,
// every other pixel within 1/255. Skipping (blocks whose range stays below the value) and the
// midpoints decided without reads in blocks the maps mark empty give the same bits as --ess none.
TEST_F(Blend, IsoMatchesTheOracleAndSkippingNeverChangesABit) {
  const Volume cases[] = {make(SynthShape::Shells, {60, 50, 44}, VoxelType::UInt8, 0.08, upper_ramp),
                          make(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt16, 0.12, colourful)};
  for (const Volume& v : cases) {
    VolumeRenderer renderer(shared_context());
    renderer.set_options({.cell_skipping = true});
    renderer.upload_volume(v.volume, v.mapping, 4);
    renderer.set_lut(v.lut);
    const auto views = skipping_views(v.volume.info, 64, 56);
    const std::string type(voxel_type_name(v.volume.info.type));
    for (const ViewRays& rays : views)
      for (const auto& [level, sampling] : {std::pair{0.4, 1.0}, {0.7, 1.0}, {0.5, 0.25}}) {
        // Sampling 0.25: steps of up to 4 voxels, so that bisection midpoints fall in blocks the
        // maps mark empty (decided there without a read).
        RenderSettings s = settings(64, 56);
        s.sampling = sampling;
        s.blend = BlendMode::Iso;
        s.iso_value = v.mapping.lo + level * (v.mapping.hi - v.mapping.lo);
        s.effects.shading = true;
        s.ess = EssMode::None;
        const ImageRGBA none = renderer.render(rays, s);
        const ImageRGBA cpu = reference_render(v.volume, v.lut, v.mapping, rays, s).image;
        size_t over = 0, lit = 0;
        int within = 0;
        for (size_t p = 0; p < none.pixels.size() / 4; ++p) {
          int d = 0;
          for (int c = 0; c < 4; ++c)
            d = std::max(d, int(std::lround(std::abs(std::clamp(none.pixels[4 * p + c], 0.0f, 1.0f) -
                                                     std::clamp(cpu.pixels[4 * p + c], 0.0f, 1.0f)) * 255.0)));
          if (d > 1) ++over;
          else within = std::max(within, d);
          lit += none.pixels[4 * p + 3] > 0.0f;
        }
        std::printf("[ oracle ] iso %-6s at %.1f, sampling %.2f: %zu of %zu pixels lit, %zu over 1/255, the others within %d/255\n",
                    type.c_str(), level, sampling, lit, none.pixels.size() / 4, over, within);
        EXPECT_GT(lit, none.pixels.size() / 4 / 100) << "the surface must cover part of the picture";
        EXPECT_LE(over * 200, none.pixels.size() / 4) << type;
        const uint64_t all = renderer.count(rays, s).volume_samples;
        for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic})
          for (const bool ert : {true, false}) {
            s.ess = ess;
            s.early_ray_termination = ert;
            s.cells = CellSkipping::On;  // not used by iso (the cell map follows the table's opacity)
            EXPECT_TRUE(same_bits(none, renderer.render(rays, s)))
                << "iso with " << ess_mode_name(ess) << " changed the image";
            EXPECT_LT(renderer.count(rays, s).volume_samples, all) << "skipping took every sample";
          }
        s.ess = EssMode::None, s.early_ray_termination = true, s.cells = CellSkipping::Off;
        RenderSettings c = s;
        c.blend = BlendMode::Mip;
        c.effects.shading = false;
        EXPECT_FALSE(same_bits(none, renderer.render(rays, c))) << "iso drew the MIP picture";
      }
  }
}
