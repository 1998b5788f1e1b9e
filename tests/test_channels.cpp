// Several channels drawn together (issue 28; shaders/raycast_channels.glsl): every blend mode
// matches the CPU oracle's channel mixing (max 1/255 per channel), skipping never changes a bit,
// a channel that is transparent everywhere changes nothing in the sum modes, and two channels of
// pure red and green add up to yellow.
#include <gtest/gtest.h>

#include <cstring>

#include "core/synth.hpp"
#include "gpu_test_support.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"
#include "util/error.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class Channels : public GpuTest {};

constexpr BlendMode kModes[] = {BlendMode::Composite, BlendMode::Mip, BlendMode::Average, BlendMode::Additive,
                                BlendMode::MinIp};

// Three channels of one grid: shells, blobs and a shifted copy of the shells (as a microscope's
// channels overlap in part), each with its colour and a window over its upper values.
struct Channeled {
  std::vector<DenseVolume> volumes;
  ValueMapping mapping;
  std::vector<float> luts;
  std::vector<const DenseVolume*> pointers() const {
    std::vector<const DenseVolume*> p;
    for (const DenseVolume& v : volumes) p.push_back(&v);
    return p;
  }
};

DenseVolume shifted(const DenseVolume& v, int dx) {
  DenseVolume out = v;
  const auto& d = v.info.dims;
  const size_t texel = voxel_size(v.info.type);
  for (size_t z = 0; z < d[2]; ++z)
    for (size_t y = 0; y < d[1]; ++y)
      for (size_t x = 0; x < d[0]; ++x) {
        const size_t from = (z * d[1] + y) * d[0] + std::min<size_t>(d[0] - 1, x + size_t(dx));
        std::memcpy(&out.data[((z * d[1] + y) * d[0] + x) * texel], &v.data[from * texel], texel);
      }
  return out;
}

Channeled make(const Dims& dims, VoxelType type, double gamma = 1.0) {
  Channeled c;
  c.volumes.push_back(synth(SynthShape::Shells, dims, type, 0.1));
  c.volumes.push_back(synth(SynthShape::Blobs, dims, type, 0.1));
  c.volumes.push_back(shifted(c.volumes[0], 5));
  double lo = 1e300, hi = -1e300;
  for (const DenseVolume& v : c.volumes) {
    const auto [a, b] = value_range(v);
    lo = std::min(lo, a), hi = std::max(hi, b);
  }
  c.mapping = make_value_mapping(type, lo, hi, shader::kLutSize);
  const std::array<double, 3> colours[] = {{1, 0, 0}, {0, 1, 0}, {0.2, 0.4, 1}};
  for (size_t k = 0; k < 3; ++k) {
    const double w0 = lo + (0.45 + 0.05 * k) * (hi - lo);
    const auto lut = build_lut(TransferFunction::window(colours[k], w0, hi, gamma), c.mapping, shader::kLutSize);
    c.luts.insert(c.luts.end(), lut.begin(), lut.end());
  }
  return c;
}

// The tables with opacity a -> 1 - a (MinIp's tests: an opaque background, clear upper values).
std::vector<float> inverted(std::vector<float> luts) {
  for (size_t k = 0; k < luts.size() / 4; ++k) luts[4 * k + 3] = 1.0f - luts[4 * k + 3];
  return luts;
}

}  // namespace

TEST_F(Channels, EveryModeMatchesTheOracle) {
  const Channeled cases[] = {make({48, 40, 36}, VoxelType::UInt8), make({40, 36, 30}, VoxelType::UInt16, 0.7)};
  for (const Channeled& c : cases) {
    VolumeRenderer renderer(shared_context());
    const auto channels = c.pointers();
    renderer.upload_channels(channels, c.mapping);
    renderer.set_lut(c.luts);
    const Vec3 extent = c.volumes[0].info.extent();
    const ViewRays rays = make_view_rays(default_view(extent), c.volumes[0].info.spacing, 56, 48);
    for (const BlendMode mode : kModes)
      for (const bool ert : {true, false}) {
        RenderSettings s = settings(56, 48);
        s.blend = mode;
        s.early_ray_termination = ert;
        // MinIp of windows (a transparent background) is black: its tables are inverted.
        const std::vector<float> luts = mode == BlendMode::MinIp ? inverted(c.luts) : c.luts;
        renderer.set_lut(luts);
        const ImageRGBA gpu = renderer.render(rays, s);
        const ReferenceResult cpu = reference_render_channels(channels, luts, c.mapping, rays, s);
        const int d = max_diff_8bit(gpu, cpu.image);
        std::printf("[ oracle ] 3 channels %-9s %-7s ERT %-3s max 8-bit difference %d\n", blend_mode_name(mode),
                    std::string(voxel_type_name(c.volumes[0].info.type)).c_str(), ert ? "on" : "off", d);
        EXPECT_LE(d, 1) << blend_mode_name(mode);
        if (!ert) EXPECT_EQ(renderer.count(rays, s).volume_samples, cpu.samples) << "samples of every channel";
        // Not channel 0 alone: the other channels took part.
        VolumeRenderer one(shared_context());
        one.upload_volume(c.volumes[0], c.mapping);
        one.set_lut(std::vector<float>(luts.begin(), luts.begin() + 4 * shader::kLutSize));
        EXPECT_GT(max_diff_8bit(gpu, one.render(rays, s)), 8) << blend_mode_name(mode);
      }
  }
}

TEST_F(Channels, SkippingNeverChangesABitInAnyMode) {
  const Channeled c = make({60, 50, 44}, VoxelType::UInt8);
  VolumeRenderer renderer(shared_context());
  renderer.upload_channels(c.pointers(), c.mapping, 4);
  renderer.set_lut(c.luts);
  const auto views = skipping_views(c.volumes[0].info, 64, 56);
  for (const ViewRays& rays : views)
    for (const BlendMode mode : kModes)
      for (const bool ert : {true, false}) {
        RenderSettings s = settings(64, 56);
        s.blend = mode;
        s.early_ray_termination = ert;
        s.ess = EssMode::None;
        // MinIp skips where every channel is opaque: its tables are the windows' opacity
        // inverted (opaque background, clear upper values).
        renderer.set_lut(mode == BlendMode::MinIp ? inverted(c.luts) : c.luts);
        const ImageRGBA none = renderer.render(rays, s);
        const uint64_t all = renderer.count(rays, s).volume_samples;
        for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
          s.ess = ess;
          const ImageRGBA skipped = renderer.render(rays, s);
          EXPECT_TRUE(same_bits(none, skipped)) << blend_mode_name(mode) << " with " << ess_mode_name(ess)
                                                << " changed the image (max 8-bit difference "
                                                << max_diff_8bit(none, skipped) << ")";
          EXPECT_LT(renderer.count(rays, s).volume_samples, all) << "skipping took every sample";
        }
      }
}

// 2 to 4 channels in memory are packed as the components of one texel (one fetch per texel for
// all of them): the same bits as stacked along z, for every type, count and mode, with and without
// skipping; 5 channels stay stacked.
TEST_F(Channels, PackedTexelsDrawTheStackedChannelsBits) {
  // Two renderers for every case (pipelines are compiled per renderer): every mode, with and
  // without skipping, for 3 uint8 channels; MIP and composite with skipping elsewhere.
  VolumeRenderer packed(shared_context()), stacked(shared_context());
  RendererOptions off = stacked.options();
  off.pack_channels = false;
  stacked.set_options(off);
  for (const VoxelType type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    Channeled c = make({36, 30, 26}, type, type == VoxelType::UInt16 ? 0.7 : 1.0);
    c.volumes.push_back(shifted(c.volumes[1], 3));
    c.volumes.push_back(shifted(c.volumes[1], 7));
    const std::vector<float> table(c.luts.begin(), c.luts.begin() + 4 * shader::kLutSize);  // channel 0's
    for (const uint32_t count : {2u, 3u, 4u, 5u}) {
      const bool every = type == VoxelType::UInt8 && count == 3;
      if (count == 5 && type != VoxelType::UInt8) continue;
      std::vector<const DenseVolume*> drawn = c.pointers();
      drawn.resize(count);
      std::vector<float> luts(c.luts.begin(), c.luts.begin() + std::min<size_t>(count, 3) * 4 * shader::kLutSize);
      while (luts.size() < count * 4 * shader::kLutSize) luts.insert(luts.end(), table.begin(), table.end());
      packed.upload_channels(drawn, c.mapping, 4);
      stacked.upload_channels(drawn, c.mapping, 4);
      const ViewRays rays = make_view_rays(default_view(c.volumes[0].info.extent()), c.volumes[0].info.spacing, 40, 32);
      for (const BlendMode mode : kModes) {
        if (!every && mode != BlendMode::Mip && mode != BlendMode::Composite) continue;
        for (const EssMode ess : {EssMode::None, EssMode::Chebyshev}) {
          if (!every && ess == EssMode::None) continue;
          RenderSettings s = settings(40, 32);
          s.blend = mode;
          s.ess = ess;
          const std::vector<float> t = mode == BlendMode::MinIp ? inverted(luts) : luts;
          packed.set_lut(t);
          stacked.set_lut(t);
          const ImageRGBA a = packed.render(rays, s), b = stacked.render(rays, s);
          EXPECT_EQ(packed.last_variant().packed_channels, count <= 4) << count << " channels";
          EXPECT_FALSE(stacked.last_variant().packed_channels);
          EXPECT_TRUE(same_bits(a, b)) << voxel_type_name(type) << ", " << count << " channels, "
                                       << blend_mode_name(mode) << ", " << ess_mode_name(ess)
                                       << ": max 8-bit difference " << max_diff_8bit(a, b);
        }
      }
    }
  }
}

TEST_F(Channels, ATransparentChannelChangesNothingInTheSumModes) {
  const Channeled c = make({40, 36, 32}, VoxelType::UInt8);
  const std::vector<float> first(c.luts.begin(), c.luts.begin() + 4 * shader::kLutSize);
  std::vector<float> with_clear = first;
  with_clear.resize(2 * first.size(), 0.0f);  // channel 1's table: opacity 0 everywhere
  VolumeRenderer one(shared_context()), two(shared_context());
  one.upload_volume(c.volumes[0], c.mapping);
  one.set_lut(first);
  const DenseVolume* pair[] = {&c.volumes[0], &c.volumes[1]};
  two.upload_channels(pair, c.mapping);
  two.set_lut(with_clear);
  const ViewRays rays = make_view_rays(default_view(c.volumes[0].info.extent()), c.volumes[0].info.spacing, 48, 40);
  for (const BlendMode mode : {BlendMode::Mip, BlendMode::Average, BlendMode::Additive}) {
    RenderSettings s = settings(48, 40);
    s.blend = mode;
    EXPECT_TRUE(same_bits(one.render(rays, s), two.render(rays, s))) << blend_mode_name(mode);
  }
}

TEST_F(Channels, RedPlusGreenIsYellow) {
  // Two channels equal everywhere, one red and one green: every MIP pixel has r = g and b = 0.
  const DenseVolume v = synth(SynthShape::Blobs, {32, 32, 32}, VoxelType::UInt8, 0.2);
  const auto [lo, hi] = value_range(v);
  const ValueMapping m = make_value_mapping(v.info.type, lo, hi, shader::kLutSize);
  std::vector<float> luts = build_lut(TransferFunction::window({1, 0, 0}, lo, hi), m, shader::kLutSize);
  const auto green = build_lut(TransferFunction::window({0, 1, 0}, lo, hi), m, shader::kLutSize);
  luts.insert(luts.end(), green.begin(), green.end());
  VolumeRenderer renderer(shared_context());
  const DenseVolume* pair[] = {&v, &v};
  renderer.upload_channels(pair, m);
  renderer.set_lut(luts);
  RenderSettings s = settings(40, 40);
  s.blend = BlendMode::Mip;
  const ImageRGBA image = renderer.render(make_view_rays(default_view(v.info.extent()), v.info.spacing, 40, 40), s);
  size_t lit = 0;
  for (unsigned y = 0; y < 40; ++y)
    for (unsigned x = 0; x < 40; ++x) {
      const float* p = image.at(x, y);
      EXPECT_EQ(p[0], p[1]);
      EXPECT_EQ(p[2], 0.0f);
      lit += p[0] > 0.2f;
    }
  EXPECT_GT(lit, 100u);
}

TEST_F(Channels, EffectsAndTheLinearFilterAreRefusedWithAClearError) {
  const Channeled c = make({16, 16, 16}, VoxelType::UInt8);
  VolumeRenderer renderer(shared_context());
  renderer.upload_channels(c.pointers(), c.mapping);
  renderer.set_lut(c.luts);
  const ViewRays rays = make_view_rays(default_view(c.volumes[0].info.extent()), c.volumes[0].info.spacing, 16, 16);
  RenderSettings s = settings(16, 16);
  s.effects.shading = true;
  EXPECT_THROW(renderer.render(rays, s), Error);
  s.effects.shading = false;
  s.filter = Filter::Linear;
  EXPECT_THROW(renderer.render(rays, s), Error);
  EXPECT_THROW(renderer.set_lut(std::vector<float>(c.luts.begin(), c.luts.begin() + 4 * shader::kLutSize)), Error)
      << "one table for three channels";
}
